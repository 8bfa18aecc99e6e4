//! The report's figures (SVG through `plot`): trajectory, errors, inputs,
//! convergence with the rates drawn where they were measured, excitation, estimates.

use std::path::Path;

use super::Result;
use sim::output::human;

use super::doc::Doc;
use plot::{COLORS, Panel, Series, figure};

fn series(t: &[f64], y: &[f64], name: &str, color: &'static str, dashed: bool) -> Series {
    Series {
        name: name.into(),
        points: t.iter().copied().zip(y.iter().copied()).collect(),
        color,
        dashed,
        markers: false,
    }
}

fn panel(title: &str, x: &str, y: &str, series: Vec<Series>) -> Panel {
    Panel {
        title: title.into(),
        x_label: x.into(),
        y_label: y.into(),
        series,
        log_y: false,
        x_range: None,
        equal_aspect: false,
    }
}

fn col(run: &sim::RunOutput, name: &str) -> Vec<f64> {
    run.column(name).unwrap_or_default()
}

pub fn scenario_figures(
    doc: &mut Doc,
    out: &Path,
    run: &sim::RunOutput,
    cert: Option<&crate::certify::Certificate>,
) -> Result<()> {
    let name = run.summary.scenario.name();
    trajectory_figure(doc, out, run)?;
    error_figure(doc, out, run)?;
    input_figure(doc, out, run)?;
    let panels = vec![convergence_panel(run, cert)];
    if let Some(a) = &run.summary.adaptive {
        adaptive_figures(doc, out, run, a, panels)?;
    } else {
        let svg = figure(&format!("{name}: convergence"), &panels, 1, 640.0, 340.0);
        doc.figure(
            out,
            &format!("{name}-convergence.svg"),
            &svg,
            &format!(
                "{name}: metric distance; the observed rate is the least-squares line on its fitting window, the certified rate a bound from the window's start"
            ),
        )?;
    }
    Ok(())
}

/// The 3-D trajectory (isometric projection) and the top view, actual against desired.
fn trajectory_figure(doc: &mut Doc, out: &Path, run: &sim::RunOutput) -> Result<()> {
    let name = run.summary.scenario.name();
    let (x, y, z) = (col(run, "x"), col(run, "y"), col(run, "z"));
    let (xd, yd, zd) = (col(run, "x_d"), col(run, "y_d"), col(run, "z_d"));
    let (c30, s30) = (30f64.to_radians().cos(), 30f64.to_radians().sin());
    let iso = |x: &[f64], y: &[f64], z: &[f64]| -> Vec<(f64, f64)> {
        (0..x.len())
            .map(|k| ((x[k] - y[k]) * c30, (x[k] + y[k]) * s30 - z[k]))
            .collect()
    };
    let mut p3 = panel(
        "isometric view: x right-back, y left-back, −z up",
        "(x − y)·cos 30° [m]",
        "(x + y)·sin 30° − z [m]",
        vec![
            Series {
                name: "actual".into(),
                points: iso(&x, &y, &z),
                color: COLORS[0],
                dashed: false,
                markers: false,
            },
            Series {
                name: "desired".into(),
                points: iso(&xd, &yd, &zd),
                color: COLORS[1],
                dashed: true,
                markers: false,
            },
        ],
    );
    p3.equal_aspect = true;
    let mut top = panel(
        "top view",
        "x [m]",
        "y [m]",
        vec![
            series(&x, &y, "actual", COLORS[0], false),
            series(&xd, &yd, "desired", COLORS[1], true),
        ],
    );
    top.equal_aspect = true;
    let svg = figure(
        &format!("{name}: trajectory, actual against desired (cf. paper Figs 2 and 5)"),
        &[p3, top],
        2,
        480.0,
        420.0,
    );
    doc.figure(
        out,
        &format!("{name}-trajectory.svg"),
        &svg,
        &format!("{name}: 3-D trajectory (isometric projection) and top view"),
    )?;
    Ok(())
}

/// Position and attitude errors, and the velocity error (log scale, and its first seconds).
fn error_figure(doc: &mut Doc, out: &Path, run: &sim::RunOutput) -> Result<()> {
    let name = run.summary.scenario.name();
    let t = col(run, "t");
    let axes = sim::run::AXES;
    let mut pos = Vec::new();
    let mut att = Vec::new();
    for (k, a) in axes.iter().enumerate() {
        let e: Vec<f64> = col(run, a)
            .iter()
            .zip(col(run, &format!("{a}_d")))
            .map(|(p, q)| p - q)
            .collect();
        let s = series(&t, &e, &format!("{a} − {a}_d"), COLORS[k], false);
        if k < 3 { pos.push(s) } else { att.push(s) }
    }
    let tc: Vec<f64> = run.convergence.iter().map(|c| c[0]).collect();
    let sn: Vec<f64> = run.convergence.iter().map(|c| c[2]).collect();
    let mut zoom = panel(
        "|v − v_r|, first 2 s",
        "t [s]",
        "|v − v_r| [m/s, rad/s]",
        vec![series(&tc, &sn, "|v − v_r|", COLORS[0], false)],
    );
    zoom.x_range = Some((0.0, 2.0));
    let mut vlog = panel(
        "|v − v_r| (log scale)",
        "t [s]",
        "|v − v_r|",
        vec![series(&tc, &sn, "|v − v_r|", COLORS[0], false)],
    );
    vlog.log_y = true;
    let svg = figure(
        &format!("{name}: tracking errors (cf. paper Figs 3 and 6)"),
        &[
            panel("position error", "t [s]", "error [m]", pos),
            panel("attitude error", "t [s]", "error [rad]", att),
            vlog,
            zoom,
        ],
        2,
        480.0,
        300.0,
    );
    doc.figure(
        out,
        &format!("{name}-errors.svg"),
        &svg,
        &format!("{name}: position/attitude errors, velocity error and its first seconds"),
    )?;
    Ok(())
}

/// The control forces and torques.
fn input_figure(doc: &mut Doc, out: &Path, run: &sim::RunOutput) -> Result<()> {
    let name = run.summary.scenario.name();
    let t = col(run, "t");
    let tau_series = |axes: std::ops::Range<usize>| -> Vec<Series> {
        axes.map(|k| {
            series(
                &t,
                &col(run, &format!("tau{}", k + 1)),
                &format!("τ{}", k + 1),
                COLORS[k],
                false,
            )
        })
        .collect()
    };
    let (forces, torques) = (tau_series(0..3), tau_series(3..6));
    let svg = figure(
        &format!("{name}: control inputs (cf. paper Figs 4 and 7)"),
        &[
            panel("forces (surge, sway, heave)", "t [s]", "force [N]", forces),
            panel(
                "torques (roll, pitch, yaw)",
                "t [s]",
                "torque [N m]",
                torques,
            ),
        ],
        2,
        480.0,
        300.0,
    );
    doc.figure(
        out,
        &format!("{name}-inputs.svg"),
        &svg,
        &format!("{name}: control forces and torques"),
    )?;
    Ok(())
}

/// The metric distance the observed rate was fitted on, with the fitted line drawn on
/// its window and the certified rate as a bound from the window's start.
fn convergence_panel(run: &sim::RunOutput, cert: Option<&crate::certify::Certificate>) -> Panel {
    let s = &run.summary.scenario;
    let tc: Vec<f64> = run.convergence.iter().map(|c| c[0]).collect();
    let d = crate::certify::observed_distance(run, s);
    let what = if s.adaptive().is_some() {
        "(η, v, θ̂) to (η_d, v_r, Θ), metric M2"
    } else {
        "(η, v) to (η_d, v_r), metric M1"
    };
    let mut dist = panel(
        &format!("metric distance, {what}"),
        "t [s]",
        "distance",
        vec![series(&tc, &d, "distance", COLORS[0], false)],
    );
    dist.log_y = true;
    let Some(c) = cert else { return dist };
    let Some(o) = &c.observed else { return dist };
    let window: Vec<f64> = tc
        .iter()
        .copied()
        .filter(|t| *t >= o.window[0] && *t <= o.window[1])
        .collect();
    let d1 = tc
        .iter()
        .position(|t| *t >= o.window[0])
        .map_or(f64::NAN, |k| d[k]);
    if c.certified_rate > 0.0 && d1.is_finite() {
        dist.series.push(Series {
            name: format!("certified bound d(t₁)·e^(−{:.4}(t − t₁))", c.certified_rate),
            points: window
                .iter()
                .map(|t| (*t, d1 * (-c.certified_rate * (t - o.window[0])).exp()))
                .collect(),
            color: COLORS[1],
            dashed: true,
            markers: false,
        });
    }
    dist.series.push(Series {
        name: format!(
            "observed: least-squares fit e^(−{:.4} t) on [{}, {}] s",
            o.fitted_rate,
            human(o.window[0]),
            human(o.window[1])
        ),
        points: window
            .iter()
            .map(|t| (*t, (o.fitted_log_intercept - o.fitted_rate * t).exp()))
            .collect(),
        color: COLORS[2],
        dashed: true,
        markers: false,
    });
    dist
}

fn adaptive_figures(
    doc: &mut Doc,
    out: &Path,
    run: &sim::RunOutput,
    a: &sim::run::AdaptiveSummary,
    mut panels: Vec<Panel>,
) -> Result<()> {
    let s = &run.summary.scenario;
    let name = s.name();
    let t = col(run, "t");
    let caption = if a.structural_null_directions > 0 {
        let mut lp = panel(
            "λ_min(Z(t)) on the identifiable subspace (log scale)",
            "t [s]",
            "λ_min",
            vec![series(
                &t,
                &col(run, "lambda_min_z_identifiable")
                    .iter()
                    .map(|l| l.max(1e-300))
                    .collect::<Vec<_>>(),
                "λ_min on the complement of the structural null directions",
                COLORS[3],
                false,
            )],
        );
        lp.log_y = true;
        panels.push(lp);
        panels.push(panel(
            "nᵀZ(t)n along the structural null direction (zero up to round-off)",
            "t [s]",
            "nᵀZn",
            vec![series(
                &t,
                &col(run, "z_structural_null"),
                "nᵀZn",
                COLORS[4],
                false,
            )],
        ));
        format!(
            "{name}: metric distance with the rates; λ_min(Z) on the identifiable subspace (≥ {:.3e} after the settling time); along the structural null direction max |nᵀZn| = {:.1e}",
            a.lambda_min_z_identifiable_after_settle, a.max_abs_z_structural_null
        )
    } else {
        let mut lp = panel(
            "λ_min(Z(t)) (log scale)",
            "t [s]",
            "λ_min(Z)",
            vec![series(
                &t,
                &col(run, "lambda_min_z")
                    .iter()
                    .map(|l| l.max(1e-300))
                    .collect::<Vec<_>>(),
                "λ_min(Z)",
                COLORS[3],
                false,
            )],
        );
        lp.log_y = true;
        panels.push(lp);
        format!(
            "{name}: metric distance with the rates; λ_min(Z) (≥ {:.3e} after the settling time)",
            a.lambda_min_z_after_settle
        )
    };
    let svg = figure(
        &format!("{name}: convergence and excitation"),
        &panels,
        2,
        480.0,
        320.0,
    );
    doc.figure(out, &format!("{name}-convergence.svg"), &svg, &caption)?;
    // parameter grid
    let mut grid = Vec::new();
    for p in &a.parameters {
        let est = col(run, &format!("hat_{}", p.name));
        let truth = vec![p.true_value; t.len()];
        grid.push(panel(
            &format!("{} (final error {:.1e})", p.name, p.final_error),
            "t [s]",
            "",
            vec![
                series(&t, &est, "", COLORS[0], false),
                series(&t, &truth, "", COLORS[1], true),
            ],
        ));
    }
    let svg = figure(
        &format!(
            "{name}: the {} estimates (blue) against their true values (red, dashed) (cf. paper Fig. 8)",
            a.parameters.len()
        ),
        &grid,
        4,
        300.0,
        200.0,
    );
    doc.figure(
        out,
        &format!("{name}-estimates.svg"),
        &svg,
        &format!("{name}: parameter estimates against true values"),
    )
}
