//! Small, dependency-free SVG charts (lines and scatters) for the reports and the
//! benchmarks: panels with axes, ticks, labels, legends, optional log scale;
//! deterministic output (fixed number formatting).

use std::fmt::Write;

/// One line of a panel.
pub struct Series {
    /// Legend label.
    pub name: String,
    /// Points `(x, y)`.
    pub points: Vec<(f64, f64)>,
    /// Stroke colour.
    pub color: &'static str,
    /// Dashed line.
    pub dashed: bool,
    /// Points as dots, unconnected (a scatter).
    pub markers: bool,
}

/// One chart.
pub struct Panel {
    /// Title above the chart.
    pub title: String,
    /// X-axis label (with unit).
    pub x_label: String,
    /// Y-axis label (with unit).
    pub y_label: String,
    /// Lines.
    pub series: Vec<Series>,
    /// Logarithmic y axis.
    pub log_y: bool,
    /// Restrict the x range.
    pub x_range: Option<(f64, f64)>,
    /// Keep the aspect ratio 1:1 (for trajectories).
    pub equal_aspect: bool,
}

/// Colours used for up to six axes.
pub const COLORS: [&str; 6] = [
    "#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf",
];

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

fn nice_ticks(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    let span = (hi - lo).max(1e-300);
    let raw = span / n as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 2.5, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    let start = (lo / step).ceil() * step;
    let mut out = Vec::new();
    let mut t = start;
    while t <= hi + step * 1e-9 && out.len() < 50 {
        out.push(if t.abs() < step * 1e-9 { 0.0 } else { t });
        t += step;
    }
    out
}

fn fmt_tick(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else if v.abs() >= 1e4 || v.abs() < 1e-2 {
        format!("{v:.0e}")
    } else {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

fn thin(points: &[(f64, f64)], max: usize) -> Vec<(f64, f64)> {
    if points.len() <= max {
        return points.to_vec();
    }
    let step = points.len().div_ceil(max);
    let mut out: Vec<(f64, f64)> = points.iter().step_by(step).copied().collect();
    if let Some(l) = points.last()
        && out.last() != Some(l)
    {
        out.push(*l);
    }
    out
}

fn draw_panel(svg: &mut String, p: &Panel, ox: f64, oy: f64, w: f64, h: f64) {
    let (ml, mr, mt, mb) = (62.0, 12.0, 26.0, 42.0);
    let (pw, ph) = (w - ml - mr, h - mt - mb);
    let (xs, ys) = panel_ranges(p, pw, ph);
    let f = Frame {
        ox,
        oy,
        h,
        ml,
        mt,
        pw,
        ph,
        xs,
        ys,
        log_y: p.log_y,
    };
    draw_axes(svg, p, &f);
    draw_series(svg, p, &f);
    draw_legend(svg, p, &f);
}

/// Where a panel's plot area lies on the page and which data ranges it shows.
struct Frame {
    ox: f64,
    oy: f64,
    h: f64,
    ml: f64,
    mt: f64,
    pw: f64,
    ph: f64,
    xs: (f64, f64),
    /// In plotted units (`log10 y` for a log axis).
    ys: (f64, f64),
    log_y: bool,
}

impl Frame {
    fn left(&self) -> f64 {
        self.ox + self.ml
    }
    fn top(&self) -> f64 {
        self.oy + self.mt
    }
    fn px(&self, x: f64) -> f64 {
        self.left() + (x - self.xs.0) / (self.xs.1 - self.xs.0) * self.pw
    }
    /// A data value's page `y`.
    fn py(&self, y: f64) -> f64 {
        let t = if self.log_y { y.max(1e-300).log10() } else { y };
        self.pyt(t)
    }
    /// A plotted-unit value's page `y`.
    fn pyt(&self, t: f64) -> f64 {
        self.top() + self.ph - (t - self.ys.0) / (self.ys.1 - self.ys.0) * self.ph
    }
}

/// The x range and the (plotted-unit) y range of a panel: the data's, padded, or
/// `x_range`; equal scales on both axes for `equal_aspect`.
fn panel_ranges(p: &Panel, pw: f64, ph: f64) -> ((f64, f64), (f64, f64)) {
    let tr = |y: f64| if p.log_y { y.max(1e-300).log10() } else { y };
    let mut xs = (f64::INFINITY, f64::NEG_INFINITY);
    let mut ys = (f64::INFINITY, f64::NEG_INFINITY);
    for s in &p.series {
        for &(x, y) in &s.points {
            if let Some((a, b)) = p.x_range
                && (x < a || x > b)
            {
                continue;
            }
            if !x.is_finite() || !y.is_finite() || (p.log_y && y <= 0.0) {
                continue;
            }
            xs = (xs.0.min(x), xs.1.max(x));
            ys = (ys.0.min(tr(y)), ys.1.max(tr(y)));
        }
    }
    if let Some(r) = p.x_range {
        xs = r;
    }
    if !xs.0.is_finite() {
        xs = (0.0, 1.0);
        ys = (0.0, 1.0);
    }
    if ys.1 - ys.0 < 1e-12 * ys.1.abs().max(1e-300) {
        ys = (ys.0 - 0.5, ys.1 + 0.5);
    }
    let pad = 0.04 * (ys.1 - ys.0);
    ys = (ys.0 - pad, ys.1 + pad);
    if p.x_range.is_none() && p.equal_aspect {
        let padx = 0.04 * (xs.1 - xs.0);
        xs = (xs.0 - padx, xs.1 + padx);
    }
    if p.equal_aspect {
        let (sx, sy) = ((xs.1 - xs.0) / pw, (ys.1 - ys.0) / ph);
        let s = sx.max(sy);
        let (cx, cy) = (0.5 * (xs.0 + xs.1), 0.5 * (ys.0 + ys.1));
        xs = (cx - 0.5 * s * pw, cx + 0.5 * s * pw);
        ys = (cy - 0.5 * s * ph, cy + 0.5 * s * ph);
    }
    (xs, ys)
}

/// Frame, title, ticks, grid and axis labels.
fn draw_axes(svg: &mut String, p: &Panel, f: &Frame) {
    let (pw, ph) = (f.pw, f.ph);
    let _ = writeln!(
        svg,
        r##"<rect x="{:.1}" y="{:.1}" width="{pw:.1}" height="{ph:.1}" fill="#ffffff" stroke="#444444" stroke-width="1"/>"##,
        f.left(),
        f.top()
    );
    let _ = writeln!(
        svg,
        r##"<text x="{:.1}" y="{:.1}" font-size="13" font-weight="bold" text-anchor="middle">{}</text>"##,
        f.left() + pw / 2.0,
        f.oy + 17.0,
        esc(&p.title)
    );
    for t in nice_ticks(f.xs.0, f.xs.1, 6) {
        let x = f.px(t);
        let _ = writeln!(
            svg,
            r##"<line x1="{x:.1}" y1="{:.1}" x2="{x:.1}" y2="{:.1}" stroke="#dddddd"/><text x="{x:.1}" y="{:.1}" font-size="10" text-anchor="middle">{}</text>"##,
            f.top(),
            f.top() + ph,
            f.top() + ph + 13.0,
            fmt_tick(t)
        );
    }
    let yticks: Vec<(f64, String)> = if p.log_y {
        let (a, b) = (f.ys.0.floor() as i32, f.ys.1.ceil() as i32);
        let every = ((b - a) / 6).max(1);
        (a..=b)
            .filter(|e| (e - a) % every == 0)
            .map(|e| (e as f64, format!("1e{e}")))
            .filter(|(t, _)| *t >= f.ys.0 && *t <= f.ys.1)
            .collect()
    } else {
        nice_ticks(f.ys.0, f.ys.1, 5)
            .into_iter()
            .map(|t| (t, fmt_tick(t)))
            .collect()
    };
    for (t, label) in yticks {
        let y = f.pyt(t);
        let _ = writeln!(
            svg,
            r##"<line x1="{:.1}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="#dddddd"/><text x="{:.1}" y="{:.1}" font-size="10" text-anchor="end">{}</text>"##,
            f.left(),
            f.left() + pw,
            f.left() - 4.0,
            y + 3.5,
            label
        );
    }
    let _ = writeln!(
        svg,
        r##"<text x="{:.1}" y="{:.1}" font-size="11" text-anchor="middle">{}</text>"##,
        f.left() + pw / 2.0,
        f.oy + f.h - 8.0,
        esc(&p.x_label)
    );
    let _ = writeln!(
        svg,
        r##"<text x="{:.1}" y="{:.1}" font-size="11" text-anchor="middle" transform="rotate(-90 {:.1} {:.1})">{}</text>"##,
        f.ox + 14.0,
        f.top() + ph / 2.0,
        f.ox + 14.0,
        f.top() + ph / 2.0,
        esc(&p.y_label)
    );
    let _ = writeln!(
        svg,
        r#"<clipPath id="c{:.0}_{:.0}"><rect x="{:.1}" y="{:.1}" width="{pw:.1}" height="{ph:.1}"/></clipPath>"#,
        f.ox,
        f.oy,
        f.left(),
        f.top()
    );
}

/// Each series as a clipped path (thinned to 1500 points) or as markers.
fn draw_series(svg: &mut String, p: &Panel, f: &Frame) {
    for s in &p.series {
        let pts: Vec<(f64, f64)> = s
            .points
            .iter()
            .filter(|(x, y)| x.is_finite() && y.is_finite() && !(p.log_y && *y <= 0.0))
            .filter(|(x, _)| p.x_range.is_none_or(|(a, b)| *x >= a && *x <= b))
            .copied()
            .collect();
        if s.markers {
            for (x, y) in &pts {
                let _ = writeln!(
                    svg,
                    r#"<circle cx="{:.1}" cy="{:.1}" r="2.2" fill="{}" fill-opacity="0.7"/>"#,
                    f.px(*x),
                    f.py(*y),
                    s.color
                );
            }
            continue;
        }
        let pts = thin(&pts, 1500);
        if pts.is_empty() {
            continue;
        }
        let mut d = String::new();
        for (k, (x, y)) in pts.iter().enumerate() {
            let _ = write!(
                d,
                "{}{:.1},{:.1}",
                if k == 0 { "M" } else { " L" },
                f.px(*x),
                f.py(*y)
            );
        }
        let dash = if s.dashed {
            r#" stroke-dasharray="6,4""#
        } else {
            ""
        };
        let _ = writeln!(
            svg,
            r#"<path d="{d}" fill="none" stroke="{}" stroke-width="1.4"{dash} clip-path="url(#c{:.0}_{:.0})"/>"#,
            s.color, f.ox, f.oy
        );
    }
}

/// The legend, top right, for the named series.
fn draw_legend(svg: &mut String, p: &Panel, f: &Frame) {
    let mut ly = f.top() + 12.0;
    for s in &p.series {
        if s.name.is_empty() {
            continue;
        }
        let lx = f.left() + f.pw - 118.0;
        let dash = if s.dashed {
            r#" stroke-dasharray="6,4""#
        } else {
            ""
        };
        let _ = writeln!(
            svg,
            r##"<line x1="{lx:.1}" y1="{ly:.1}" x2="{:.1}" y2="{ly:.1}" stroke="{}" stroke-width="2"{dash}/><text x="{:.1}" y="{:.1}" font-size="10">{}</text>"##,
            lx + 18.0,
            s.color,
            lx + 22.0,
            ly + 3.5,
            esc(&s.name)
        );
        ly += 13.0;
    }
}

/// A figure of panels on a grid, as an SVG document.
pub fn figure(title: &str, panels: &[Panel], cols: usize, panel_w: f64, panel_h: f64) -> String {
    let rows = panels.len().div_ceil(cols.max(1));
    let (w, h) = (panel_w * cols as f64, panel_h * rows as f64 + 30.0);
    let mut svg = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w:.0}\" height=\"{h:.0}\" viewBox=\"0 0 {w:.0} {h:.0}\" font-family=\"DejaVu Sans, Arial, sans-serif\">\n<rect width=\"100%\" height=\"100%\" fill=\"#fafafa\"/>\n<text x=\"{:.1}\" y=\"20\" font-size=\"15\" font-weight=\"bold\" text-anchor=\"middle\">{}</text>\n",
        w / 2.0,
        esc(title)
    );
    for (k, p) in panels.iter().enumerate() {
        let (r, c) = (k / cols, k % cols);
        draw_panel(
            &mut svg,
            p,
            c as f64 * panel_w,
            30.0 + r as f64 * panel_h,
            panel_w,
            panel_h,
        );
    }
    svg.push_str("</svg>\n");
    svg
}

/// One line of a work–precision diagram: `(wall seconds, error)` points.
pub struct WorkPrecisionLine {
    /// Legend text.
    pub name: String,
    /// Stroke colour.
    pub color: &'static str,
    /// `(wall, error on every output)` per run.
    pub points: Vec<(f64, f64)>,
}

/// The work–precision diagram (error on every output against wall time, the field's
/// standard comparison of integrators), both on log scales (x as log₁₀ of the wall
/// time, since the chart's log axis is y only).
pub fn work_precision_diagram(name: &str, lines: &[WorkPrecisionLine]) -> String {
    let series = lines
        .iter()
        .flat_map(|l| {
            let pts: Vec<(f64, f64)> = l.points.iter().map(|(w, e)| (w.log10(), *e)).collect();
            [
                Series {
                    name: l.name.clone(),
                    points: pts.clone(),
                    color: l.color,
                    dashed: false,
                    markers: false,
                },
                Series {
                    name: String::new(),
                    points: pts,
                    color: l.color,
                    dashed: false,
                    markers: true,
                },
            ]
        })
        .collect();
    let panel = Panel {
        title: format!("{name}: error on every output (η, v, θ̂, τ) against wall time"),
        x_label: "log₁₀ of the wall time [s] (integration and recording, outputs every 1 s)".into(),
        y_label: "max |x − x_ref| / (1 + |x_ref|)".into(),
        series,
        log_y: true,
        x_range: None,
        equal_aspect: false,
    };
    figure(
        &format!("Work–precision, {name}"),
        &[panel],
        1,
        760.0,
        460.0,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn figures_are_well_formed_and_deterministic() {
        let p = || Panel {
            title: "a < b".into(),
            x_label: "t [s]".into(),
            y_label: "e [m]".into(),
            series: vec![Series {
                name: "x".into(),
                points: (0..100)
                    .map(|i| (i as f64, (i as f64 * 0.1).exp()))
                    .collect(),
                color: COLORS[0],
                dashed: false,
                markers: false,
            }],
            log_y: true,
            x_range: None,
            equal_aspect: false,
        };
        let a = figure("t", &[p()], 1, 400.0, 300.0);
        let b = figure("t", &[p()], 1, 400.0, 300.0);
        assert_eq!(a, b);
        assert!(a.contains("a &lt; b"));
        assert!(roxml_like_balanced(&a));
    }

    fn roxml_like_balanced(s: &str) -> bool {
        s.matches("<svg").count() == 1 && s.trim_end().ends_with("</svg>")
    }

    #[test]
    fn ticks_are_round_numbers() {
        assert_eq!(
            nice_ticks(0.0, 100.0, 5),
            vec![0.0, 20.0, 40.0, 60.0, 80.0, 100.0]
        );
    }
}
