//! The sweep report: `sweep.md` (figures as SVG files beside it) and a self-contained
//! `sweep.html` (the same blocks, figures inline). Every number is computed from the
//! merged table; timing comes only from the manifests' wall-time fields.

use std::fmt::Write;
use std::path::Path;

use crate::stats::{quantile, spearman, wilson};
use crate::table::{Columns, TableError};
use crate::{Manifest, Plan, Status};
use plot::{COLORS, Panel, Series, figure};

/// One block of the report.
enum Block {
    Heading(usize, String),
    Para(String),
    Table(Vec<String>, Vec<Vec<String>>),
    Figure { file: String, svg: String },
}

/// The report of a merged sweep.
pub struct Report {
    blocks: Vec<Block>,
    headline: String,
}

/// Metrics summarised, with labels: `(column, label)`.
const METRICS: [(&str, &str); 10] = [
    ("rms_position_error", "RMS position error on the window [m]"),
    (
        "max_position_error",
        "largest position error on the window [m]",
    ),
    ("convergence_time", "convergence time [s]"),
    ("rms_tau", "RMS |τ| [N, N m]"),
    ("saturation_fraction", "fraction of time saturated"),
    (
        "max_estimate_error",
        "largest final estimate error (relative)",
    ),
    ("lambda_min_z_final", "λ_min(Z(T))"),
    ("max_velocity_fraction", "max |v_i| / v_max,i"),
    ("max_pitch_fraction", "max |θ| / θ_max"),
    ("steps_accepted", "integrator steps"),
];

fn g(x: f64) -> String {
    if x == 0.0 {
        "0".into()
    } else if x.fract() == 0.0 && x.abs() < 1e9 {
        format!("{x:.0}")
    } else if x.abs() >= 1e4 || x.abs() < 1e-3 {
        format!("{x:.3e}")
    } else {
        format!("{x:.4}")
    }
}

/// Column `col` as doubles; absent (`None`) or unreadable (an error).
fn values(t: &dyn Columns, col: &str) -> Result<Option<Vec<Option<f64>>>, TableError> {
    t.numbers(col)
}

fn sorted_finite(v: &[Option<f64>]) -> Vec<f64> {
    let mut s: Vec<f64> = v
        .iter()
        .flatten()
        .copied()
        .filter(|x| x.is_finite())
        .collect();
    s.sort_by(f64::total_cmp);
    s
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// A figure of `panels` as the file `file`: `(columns, panel width, panel height)`.
fn figure_block(
    file: &str,
    title: &str,
    panels: &[Panel],
    (columns, w, h): (usize, f64, f64),
) -> Block {
    Block::Figure {
        file: file.into(),
        svg: figure(title, panels, columns, w, h),
    }
}

/// Most order statistics an ECDF curve is drawn through.
const ECDF_POINTS: usize = 1000;
/// Most markers of the scatter figure.
const SCATTER_POINTS: usize = 2000;

/// The empirical distribution function of `v` (sorted) as a step curve: every sample's
/// step, or the steps of [`ECDF_POINTS`] evenly spaced order statistics when there are
/// more samples (so a figure's size does not grow with the sweep).
fn ecdf_panel(title: &str, label: &str, v: &[f64]) -> Panel {
    let n = v.len().max(1) as f64;
    let ranks: Vec<usize> = match v.len() <= ECDF_POINTS {
        true => (0..v.len()).collect(),
        false => (0..ECDF_POINTS)
            .map(|j| (j * (v.len() - 1) + (ECDF_POINTS - 1) / 2) / (ECDF_POINTS - 1))
            .collect(),
    };
    let mut points = Vec::with_capacity(2 * ranks.len());
    for i in ranks {
        points.push((v[i], i as f64 / n));
        points.push((v[i], (i + 1) as f64 / n));
    }
    Panel {
        title: title.into(),
        x_label: label.into(),
        y_label: "fraction of samples".into(),
        series: vec![Series {
            name: String::new(),
            points,
            color: COLORS[0],
            dashed: false,
            markers: false,
        }],
        log_y: false,
        x_range: None,
        equal_aspect: false,
    }
}

impl Report {
    /// Build the report of the merged table `t` of `plan` (its shards' `manifests`),
    /// whose folder is `dir`. The table is read a column at a time.
    pub fn new(
        plan: &Plan,
        manifests: &[Manifest],
        t: &dyn Columns,
        dir: &Path,
    ) -> Result<Report, TableError> {
        let n = t.rows();
        let status: Vec<Status> = t
            .strings("status")?
            .iter()
            .map(|s| Status::parse(s).unwrap_or(Status::Invalid))
            .collect();
        let count = |s: Status| status.iter().filter(|x| **x == s).count();
        let failed = status.iter().filter(|s| s.failed()).count();
        let left = count(Status::LeftRegion);
        let (flo, fhi) = wilson(failed, n, 1.96);
        let (llo, lhi) = wilson(left, n, 1.96);
        let base = plan.base();
        let mut b = Vec::new();
        b.push(Block::Heading(1, format!("Sweep `{}`", plan.name)));
        b.push(Block::Para(format!(
            "{n} samples ({} grid point(s) × {} replicates) of the scenario `{}` on the model `{}` (sha256 {}), controller {}, seed {}. Plan sha256 {}; {} shard(s); auv {}.",
            plan.grid_points(),
            plan.samples,
            base.name(),
            base.model().name(),
            &base.model().sha256()[..12],
            match base.controller() {
                sim::ControllerKind::Ideal => "ideal",
                sim::ControllerKind::Adaptive => "adaptive",
            },
            plan.seed,
            &plan.hash[..12],
            manifests.len(),
            env!("CARGO_PKG_VERSION"),
        )));
        b.push(Block::Heading(2, "Outcome".into()));
        b.push(Block::Table(
            vec!["status".into(), "samples".into(), "fraction".into()],
            Status::ALL
                .iter()
                .map(|s| {
                    let c = count(*s);
                    vec![
                        s.as_str().into(),
                        c.to_string(),
                        g(c as f64 / n.max(1) as f64),
                    ]
                })
                .collect(),
        ));
        let headline = format!(
            "{failed} of {n} samples failed: failure rate {} (95 % Wilson interval {}–{}); {left} left the certified region ({}–{})",
            g(failed as f64 / n.max(1) as f64),
            g(flo),
            g(fhi),
            g(llo),
            g(lhi)
        );
        b.push(Block::Para(format!(
            "{headline}. A failed sample did not reach the end (it diverged, the integrator failed, it used up the plan's work budget, or its drawn plant was refused); leaving the region means |v_i| > v_max,i or |θ| > θ_max of the model's [region], the box on which the contraction rate is certified, so the certificate does not cover that run."
        )));
        Report::varied(&mut b, t, plan)?;
        b.push(Block::Heading(
            2,
            "Metrics of the samples that reached the end".into(),
        ));
        let mut rows = Vec::new();
        for (col, label) in METRICS {
            let Some(v) = values(t, col)? else { continue };
            let s = sorted_finite(&v);
            let q = |p: f64| quantile(&s, p).map_or("-".into(), g);
            rows.push(vec![
                label.to_string(),
                s.len().to_string(),
                q(0.0),
                q(0.05),
                q(0.5),
                q(0.95),
                q(1.0),
            ]);
        }
        b.push(Block::Table(
            ["metric", "n", "min", "5 %", "median", "95 %", "max"]
                .map(String::from)
                .to_vec(),
            rows,
        ));
        Report::influence(&mut b, t, plan)?;
        Report::figures(
            &mut b,
            t,
            base.controller() == sim::ControllerKind::Adaptive,
        )?;
        Report::grid(&mut b, t, plan, &status)?;
        Report::failures(&mut b, t, &status, dir)?;
        Report::timing(&mut b, manifests);
        Ok(Report {
            blocks: b,
            headline,
        })
    }

    /// What varied: each column's base value and the range drawn.
    fn varied(b: &mut Vec<Block>, t: &dyn Columns, plan: &Plan) -> Result<(), TableError> {
        b.push(Block::Heading(2, "What varied".into()));
        let mut rows = Vec::new();
        for c in plan.value_columns() {
            let v = sorted_finite(&values(t, &c)?.unwrap_or_default());
            let base = plan
                .varied
                .iter()
                .find(|x| x.column == c)
                .map_or("grid".into(), |x| g(x.base));
            rows.push(vec![
                format!("`{c}`"),
                base,
                v.first().map_or("-".into(), |x| g(*x)),
                v.last().map_or("-".into(), |x| g(*x)),
            ]);
        }
        b.push(Block::Table(
            vec![
                "column".into(),
                "base value".into(),
                "min drawn".into(),
                "max drawn".into(),
            ],
            rows,
        ));
        Ok(())
    }

    /// Wall-clock time per shard, from the manifests.
    fn timing(b: &mut Vec<Block>, manifests: &[Manifest]) {
        b.push(Block::Heading(
            2,
            "Timing (wall clock, from the manifests)".into(),
        ));
        b.push(Block::Table(
            ["shard", "samples", "threads", "wall [s]", "samples/s"]
                .map(String::from)
                .to_vec(),
            manifests
                .iter()
                .map(|mf| {
                    vec![
                        format!("{}/{}", mf.shard.index, mf.shard.count),
                        mf.samples.len().to_string(),
                        mf.threads.to_string(),
                        format!("{:.2}", mf.wall_time_seconds),
                        format!(
                            "{:.2}",
                            mf.samples.len() as f64 / mf.wall_time_seconds.max(1e-9)
                        ),
                    ]
                })
                .collect(),
        ));
    }

    /// Spearman correlation of the headline metrics with every varied column.
    fn influence(b: &mut Vec<Block>, t: &dyn Columns, plan: &Plan) -> Result<(), TableError> {
        let targets = ["rms_position_error", "max_estimate_error"];
        let metrics = targets
            .iter()
            .map(|m| values(t, m))
            .collect::<Result<Vec<_>, _>>()?;
        let mut rows = Vec::new();
        for c in plan.value_columns() {
            let mut row = vec![format!("`{c}`")];
            let x = values(t, &c)?;
            for y in &metrics {
                let r = rank_corr(x.as_deref(), y.as_deref());
                row.push(r.map_or("-".into(), |r| format!("{r:+.3}")));
            }
            rows.push(row);
        }
        if rows.is_empty() {
            return Ok(());
        }
        b.push(Block::Heading(2, "Which varied quantity matters".into()));
        b.push(Block::Para(
            "Spearman rank correlation between each varied quantity and a metric, over the samples that reached the end (±1: the metric is a monotone function of it; near 0: no monotone dependence).".into(),
        ));
        b.push(Block::Table(
            vec![
                "varied".into(),
                "RMS position error".into(),
                "largest estimate error".into(),
            ],
            rows,
        ));
        Ok(())
    }

    fn figures(b: &mut Vec<Block>, t: &dyn Columns, adaptive: bool) -> Result<(), TableError> {
        let mut panels = Vec::new();
        let mut add = |col: &str, title: &str, label: &str| -> Result<(), TableError> {
            if let Some(v) = values(t, col)? {
                let s = sorted_finite(&v);
                if !s.is_empty() {
                    panels.push(ecdf_panel(title, label, &s));
                }
            }
            Ok(())
        };
        add(
            "rms_position_error",
            "RMS position error on the window",
            "m",
        )?;
        add("convergence_time", "convergence time", "s")?;
        add("rms_tau", "RMS control effort", "|τ|")?;
        if adaptive {
            add(
                "max_estimate_error",
                "largest final estimate error",
                "relative error",
            )?;
        }
        add(
            "max_velocity_fraction",
            "max |v_i| / v_max,i",
            "fraction of the region",
        )?;
        if panels.is_empty() {
            return Ok(());
        }
        b.push(Block::Heading(2, "Distributions (empirical CDFs)".into()));
        if t.rows() > ECDF_POINTS {
            b.push(Block::Para(format!(
                "Each curve is drawn through {ECDF_POINTS} evenly spaced order statistics of the samples (the tables above use every sample)."
            )));
        }
        b.push(figure_block(
            "figures/ecdf.svg",
            "Empirical distribution functions of the metrics",
            &panels,
            (2, 420.0, 280.0),
        ));
        Report::scatter(b, t)
    }

    /// The headline metric against the varied quantity it depends on most.
    fn scatter(b: &mut Vec<Block>, t: &dyn Columns) -> Result<(), TableError> {
        let metric = "rms_position_error";
        let y = values(t, metric)?;
        let mut best: Option<(String, f64, Vec<Option<f64>>)> = None;
        for c in t.names().into_iter().filter(|c| {
            ["plant.", "initial.", "disturbance.", "actuators.", "grid."]
                .iter()
                .any(|p| c.starts_with(p))
        }) {
            let x = values(t, &c)?;
            if let Some(r) = rank_corr(x.as_deref(), y.as_deref())
                && best.as_ref().is_none_or(|(_, b, _)| r.abs() >= b.abs())
            {
                best = Some((c, r, x.unwrap_or_default()));
            }
        }
        let (Some((col, r, x)), Some(y)) = (best, y) else {
            return Ok(());
        };
        // at most SCATTER_POINTS markers: every `stride`-th row
        let stride = x.len().div_ceil(SCATTER_POINTS).max(1);
        let points: Vec<(f64, f64)> = x
            .iter()
            .zip(&y)
            .step_by(stride)
            .filter_map(|(a, b)| Some(((*a)?, (*b)?)))
            .collect();
        let p = Panel {
            title: format!("RMS position error against {col} (Spearman {r:+.2})"),
            x_label: col.clone(),
            y_label: "RMS position error on the window [m]".into(),
            series: vec![Series {
                name: String::new(),
                points,
                color: COLORS[1],
                dashed: false,
                markers: true,
            }],
            log_y: false,
            x_range: None,
            equal_aspect: false,
        };
        let drawn = match stride {
            1 => String::new(),
            k => format!(" (every {k}th sample drawn; the correlation uses all)"),
        };
        b.push(Block::Para(format!(
            "The RMS position error against `{col}`, the varied quantity with the largest rank correlation with it{drawn}:"
        )));
        b.push(figure_block(
            "figures/scatter.svg",
            "The headline metric against its most influential varied quantity",
            &[p],
            (1, 640.0, 360.0),
        ));
        Ok(())
    }

    fn grid(
        b: &mut Vec<Block>,
        t: &dyn Columns,
        plan: &Plan,
        status: &[Status],
    ) -> Result<(), TableError> {
        if plan.grid.is_empty() {
            return Ok(());
        }
        let gp = t.integers("grid_point")?;
        let rms = values(t, "rms_position_error")?.unwrap_or_default();
        let axes = plan
            .grid
            .iter()
            .map(|a| Ok(values(t, &a.column())?.unwrap_or_default()))
            .collect::<Result<Vec<_>, TableError>>()?;
        let mut rows = Vec::new();
        for p in 0..plan.grid_points() {
            let idx: Vec<usize> = (0..gp.len()).filter(|&r| gp[r] == Some(p as i64)).collect();
            let failed = idx.iter().filter(|&&r| status[r].failed()).count();
            let (lo, hi) = wilson(failed, idx.len(), 1.96);
            let s = sorted_finite(&idx.iter().map(|&r| rms[r]).collect::<Vec<_>>());
            let mut row: Vec<String> = axes
                .iter()
                .map(|v| idx.first().and_then(|&r| v[r]).map_or("-".into(), g))
                .collect();
            row.push(format!("{failed}/{} ({}–{})", idx.len(), g(lo), g(hi)));
            row.push(quantile(&s, 0.5).map_or("-".into(), g));
            row.push(quantile(&s, 0.95).map_or("-".into(), g));
            rows.push(row);
        }
        let mut head: Vec<String> = plan.grid.iter().map(|a| a.column()).collect();
        head.extend(
            [
                "failed (95 % interval)",
                "median RMS error [m]",
                "95 % RMS error [m]",
            ]
            .map(String::from),
        );
        b.push(Block::Heading(2, "By grid point".into()));
        b.push(Block::Para("Every grid point meets the same drawn plants (common random numbers), so differences between rows are due to the grid values.".into()));
        b.push(Block::Table(head, rows));
        Ok(())
    }

    fn failures(
        b: &mut Vec<Block>,
        t: &dyn Columns,
        status: &[Status],
        dir: &Path,
    ) -> Result<(), TableError> {
        let samples = t.integers("sample")?;
        let time = values(t, "status_time")?.unwrap_or_default();
        let msg = t.strings("message")?;
        let rows: Vec<Vec<String>> = (0..status.len())
            .filter(|&r| status[r] != Status::Ok)
            .map(|r| {
                let k = samples[r].unwrap_or(-1);
                vec![
                    k.to_string(),
                    status[r].as_str().into(),
                    time[r].map_or("-".into(), g),
                    if msg[r].is_empty() {
                        "-".into()
                    } else {
                        msg[r].clone()
                    },
                    format!(
                        "`auv sweep replay {} --sample {k} --out {}/replay-{k}`",
                        dir.display(),
                        dir.display()
                    ),
                ]
            })
            .collect();
        b.push(Block::Heading(2, "Failed and out-of-region samples".into()));
        if rows.is_empty() {
            b.push(Block::Para(
                "None: every sample reached the end inside the certified region.".into(),
            ));
            return Ok(());
        }
        b.push(Block::Table(
            ["sample", "status", "at t [s]", "message", "replay"]
                .map(String::from)
                .to_vec(),
            rows,
        ));
        Ok(())
    }

    /// One line: failures and the out-of-region count with their intervals.
    pub fn headline(&self) -> &str {
        &self.headline
    }

    /// Add the section "Against the robust tube": the check's text (`summary`) and, when
    /// samples are covered, the distribution of their largest position error
    /// (`covered_errors`) with the proved `bound` drawn over it (`figures/tube.svg`).
    pub fn add_tube(&mut self, summary: &str, covered_errors: &[f64], bound: f64) {
        self.blocks
            .push(Block::Heading(2, "Against the robust tube".into()));
        self.blocks.push(Block::Para(summary.trim().to_string()));
        let mut errors = covered_errors.to_vec();
        if errors.is_empty() {
            return;
        }
        errors.sort_by(f64::total_cmp);
        let mut p = ecdf_panel(
            "covered samples against the proved bound",
            "largest position error on the window [m]",
            &errors,
        );
        p.series[0].name = "samples in the box".into();
        p.series.push(Series {
            name: "proved bound".into(),
            points: vec![(bound, 0.0), (bound, 1.0)],
            color: COLORS[1],
            dashed: true,
            markers: false,
        });
        let right = bound.max(*errors.last().expect("non-empty"));
        p.x_range = Some((0.0, 1.1 * right));
        self.blocks.push(figure_block(
            "figures/tube.svg",
            "The robust tube's bound over the distribution of observed errors",
            &[p],
            (1, 640.0, 360.0),
        ));
    }

    /// The figures as `(relative path, SVG)`.
    pub fn figure_files(&self) -> Vec<(String, String)> {
        self.blocks
            .iter()
            .filter_map(|b| match b {
                Block::Figure { file, svg } => Some((file.clone(), svg.clone())),
                _ => None,
            })
            .collect()
    }

    /// `sweep.md`.
    pub fn markdown(&self) -> String {
        let mut s = String::new();
        for b in &self.blocks {
            match b {
                Block::Heading(l, h) => {
                    let _ = writeln!(s, "{} {h}\n", "#".repeat(*l));
                }
                Block::Para(p) => {
                    let _ = writeln!(s, "{p}\n");
                }
                Block::Table(head, rows) => {
                    let _ = writeln!(s, "| {} |", head.join(" | "));
                    let _ = writeln!(s, "|{}", "---|".repeat(head.len()));
                    for r in rows {
                        let cells: Vec<String> = r.iter().map(|c| c.replace('|', "\\|")).collect();
                        let _ = writeln!(s, "| {} |", cells.join(" | "));
                    }
                    s.push('\n');
                }
                Block::Figure { file, .. } => {
                    let _ = writeln!(s, "![{file}]({file})\n");
                }
            }
        }
        s
    }

    /// `sweep.html`: self-contained (styles and figures inline).
    pub fn html(&self) -> String {
        let mut s = String::from(
            "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>auv sweep</title>\n<style>body{font-family:sans-serif;max-width:70em;margin:2em auto;padding:0 1em}table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #ccc;padding:.25em .6em;text-align:left}code{background:#f3f3f3}</style></head><body>\n",
        );
        let code = |x: &str| {
            let e = esc(x);
            let mut out = String::new();
            for (i, part) in e.split('`').enumerate() {
                if i % 2 == 1 {
                    let _ = write!(out, "<code>{part}</code>");
                } else {
                    out.push_str(part);
                }
            }
            out
        };
        for b in &self.blocks {
            match b {
                Block::Heading(l, h) => {
                    let _ = writeln!(s, "<h{l}>{}</h{l}>", code(h));
                }
                Block::Para(p) => {
                    let _ = writeln!(s, "<p>{}</p>", code(p));
                }
                Block::Table(head, rows) => {
                    s.push_str("<table><tr>");
                    for h in head {
                        let _ = write!(s, "<th>{}</th>", code(h));
                    }
                    s.push_str("</tr>\n");
                    for r in rows {
                        s.push_str("<tr>");
                        for c in r {
                            let _ = write!(s, "<td>{}</td>", code(c));
                        }
                        s.push_str("</tr>\n");
                    }
                    s.push_str("</table>\n");
                }
                Block::Figure { svg, .. } => {
                    let _ = writeln!(s, "<figure>{svg}</figure>");
                }
            }
        }
        s.push_str("</body></html>\n");
        s
    }
}

/// Spearman's correlation of two columns over the rows where both are finite.
fn rank_corr(xs: Option<&[Option<f64>]>, ys: Option<&[Option<f64>]>) -> Option<f64> {
    let (xs, ys) = (xs?, ys?);
    let (a, b): (Vec<f64>, Vec<f64>) = xs
        .iter()
        .zip(ys)
        .filter_map(|(a, b)| Some(((*a)?, (*b)?)))
        .filter(|(a, b)| a.is_finite() && b.is_finite())
        .unzip();
    spearman(&a, &b)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_ecdf_of_many_samples_is_drawn_through_its_first_last_and_spread_order_statistics() {
        let few: Vec<f64> = (0..10).map(f64::from).collect();
        let p = ecdf_panel("t", "x", &few);
        assert_eq!(p.series[0].points.len(), 20);
        assert_eq!(p.series[0].points[19], (9.0, 1.0));
        let many: Vec<f64> = (0..10_007).map(f64::from).collect();
        let pts = &ecdf_panel("t", "x", &many).series[0].points;
        assert_eq!(pts.len(), 2 * ECDF_POINTS);
        assert_eq!(pts[0], (0.0, 0.0));
        assert_eq!(pts[pts.len() - 1], (10_006.0, 1.0));
        // each drawn step is the exact step of its order statistic, in order
        let n = many.len() as f64;
        for w in pts.chunks(2) {
            let i = w[0].0;
            assert_eq!((w[0].1, w[1].1), (i / n, (i + 1.0) / n));
        }
        assert!(pts.windows(2).all(|w| w[0].0 <= w[1].0));
        // evenly spread: no gap between drawn ranks above ⌈n / (K − 1)⌉
        let gap = pts.chunks(2).map(|w| w[0].0).collect::<Vec<_>>();
        assert!(gap.windows(2).all(|w| w[1] - w[0] <= 11.0 && w[1] > w[0]));
    }
}
