//! The proof's tests for a metric that depends on some of the box's states,
//! `M(x) = P₀ + Σₛ ξₛ·Pₛ` with `ξₛ = (xₛ − cₛ)/hₛ ∈ [−1, 1]` (docs/remus100.md,
//! "A state-dependent metric"). The contraction condition becomes
//! `Q(x) = −(Ṁ + JᵀM + MJ + 2λM) ≻ 0` with `Ṁ = Σₛ ξ̇ₛ·Pₛ` along the loop, so a box's
//! test needs the enclosures of `M`, of the metric states' rates and of `J` on the box.
//! `M ≻ 0` on the whole box follows from a verified Cholesky at the `2ᵐ` vertices of the
//! `ξ`-cube (`M` is affine in `ξ`, and the smallest eigenvalue is concave). Each box is
//! judged in the coordinates of `M` at its centre (`T ≈ L⁻ᵀ`, `M(c) = LLᵀ`; any
//! nonsingular `T` is a valid congruence), by the midpoint test and by the centred test:
//! `Φ = −Q` is differentiable along every segment of a box where `J` is continuous, with
//! `∂Φ/∂xₖ = Σₛ (∂ξ̇ₛ/∂xₖ)·Pₛ + HₖᵀM + MHₖ + JᵀMₖ + MₖJ + 2λMₖ` (`Hₖ = ∂J/∂xₖ`,
//! `Mₖ = Pₛ/hₛ` when `xₖ` is the metric state `s`, else 0, `∂ξ̇ₛ/∂xₖ = J_{σₛk}/hₛ`), so
//! `Φ(x) ∈ Φ(c) + Σₖ Dₖ·δₖ + Σₖ (∂Φ/∂xₖ(box) − Dₖ)·δₖ` for any matrices `Dₖ` (the mean
//! value theorem, entry by entry): with `Dₖ ≈ ∂Φ/∂xₖ(c)` the affine part is checked at the
//! box's vertices and the rest is a radius, as for the constant metric.

use codegen::Interval;
use nalgebra::DMatrix;

use super::{MetricShape, Problem, VertexTest, condition, congruence, mid_rad};
use crate::midrad::{MidRad, round_up};
use crate::sdp::affine_metric_at;
use crate::verified::{PdOutcome, UNIT_ROUNDOFF, gamma, prove_positive_definite};

/// The vertices of `[−1, 1]ᵐ`.
fn cube_vertices(m: usize) -> impl Iterator<Item = Vec<f64>> {
    (0..1usize << m).map(move |v| {
        (0..m)
            .map(|s| if v >> s & 1 == 1 { 1.0 } else { -1.0 })
            .collect()
    })
}

/// `M(ξ)` at a vertex of the `ξ`-cube, with the rounding of its sum as the radius.
fn metric_at_vertex(parts: &[DMatrix<f64>], xi: &[f64]) -> MidRad {
    parts[1..]
        .iter()
        .zip(xi)
        .fold(MidRad::point(parts[0].clone()), |m, (p, x)| {
            m.add(&MidRad::point(p * *x))
        })
}

/// Whether `M ≻ 0` is proved on the whole box: a verified Cholesky at every vertex of the
/// `ξ`-cube (for a constant metric, of `P` itself).
pub(super) fn definite_on_box(parts: &[DMatrix<f64>]) -> bool {
    cube_vertices(parts.len() - 1).all(|xi| {
        let (sym, extra) = metric_at_vertex(parts, &xi).symmetric_part();
        matches!(
            prove_positive_definite(&sym, extra),
            PdOutcome::Proved { .. }
        )
    })
}

/// `max λ_max / min λ_min` of `M` over the vertices of the `ξ`-cube, which bounds its
/// condition number on the box (`λ_max` is convex and `λ_min` concave in `ξ`), computed.
pub(super) fn condition_on_box(parts: &[DMatrix<f64>]) -> Option<f64> {
    if parts.len() == 1 {
        return condition(&parts[0]);
    }
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for xi in cube_vertices(parts.len() - 1) {
        let e = affine_metric_at(parts, &xi).symmetric_eigenvalues();
        lo = lo.min(e.min());
        hi = hi.max(e.max());
    }
    (lo > 0.0).then(|| hi / lo)
}

/// `⟨mid, rad⟩` of an interval, the radius rounded up; `None` when not finite.
fn interval_mid_rad(x: Interval) -> Option<(f64, f64)> {
    let m = mid_rad(&[x], 1, 1)?;
    Some((m.mid[(0, 0)], m.rad[(0, 0)]))
}

/// `⟨mid, rad⟩ / h` for `h > 0`, the rounding in the radius.
fn divide(x: (f64, f64), h: f64) -> (f64, f64) {
    let m = x.0 / h;
    (
        m,
        x.1 / h * (1.0 + 4.0 * UNIT_ROUNDOFF) + m.abs() * 2.0 * UNIT_ROUNDOFF,
    )
}

/// `Tᵀ·(Ṁ + JᵀM + MJ + 2λM)·T` over enclosures of `M`, `Ṁ` and `J`, as `TᵀṀT + H + Hᵀ +
/// 2λ·G·T` with `G = TᵀM`, `H = G·J·T` (for each point, `Hᵀ = TᵀJᵀMT` as `M` is symmetric).
fn condition_in_frame(t: &MidRad, m: &MidRad, m_dot: &MidRad, j: &MidRad, lambda: f64) -> MidRad {
    let tt = t.transpose();
    let g = tt.mul(m);
    let h = g.mul(j).mul(t);
    tt.mul(m_dot)
        .mul(t)
        .add(&h)
        .add(&h.transpose())
        .add(&g.mul(t).scale(2.0 * lambda))
}

/// What a box's tests need of the metric, in the frame `T` of `M` at the box's centre.
struct MetricInFrame {
    t: MidRad,
    /// `Gₛ = TᵀPₛ` and `P̃ₛ = GₛT` for each metric state.
    g_s: Vec<MidRad>,
    p_s: Vec<MidRad>,
}

impl MetricInFrame {
    /// `None` when `M(c)` is not numerically positive definite.
    fn new(parts: &[DMatrix<f64>], xi_centre: &[f64]) -> Option<MetricInFrame> {
        let t = MidRad::point(congruence(&affine_metric_at(parts, xi_centre))?);
        let g_s: Vec<MidRad> = parts[1..]
            .iter()
            .map(|p| t.transpose().mul(&MidRad::point(p.clone())))
            .collect();
        let p_s = g_s.iter().map(|g| g.mul(&t)).collect();
        Some(MetricInFrame { t, g_s, p_s })
    }
}

/// A box's frame and enclosures for the affine metric's tests ([`Problem::affine_box`]).
pub(super) struct AffineBox {
    frame: MetricInFrame,
    m: MidRad,
    m_dot: MidRad,
    j: MidRad,
}

/// `−(Ṁ + JᵀM + MJ + 2λM)` over the box in the frame of `M` at its centre: its symmetric
/// midpoint and the 2-norm bound on the rest (the affine metric's counterpart of
/// [`Problem::box_matrix`]).
pub(super) fn affine_box_matrix(a: &AffineBox, lambda: f64) -> (DMatrix<f64>, f64) {
    condition_in_frame(&a.frame.t, &a.m, &a.m_dot, &a.j, lambda)
        .scale(-1.0)
        .symmetric_part()
}

impl Problem<'_> {
    /// The enclosures of `M` and `Ṁ` on the box `b` (interval arguments `x`).
    fn metric_on(
        &self,
        (b, x): (&[[f64; 2]], &[Interval]),
        parts: &[DMatrix<f64>],
    ) -> Option<(MidRad, MidRad)> {
        let shape: &MetricShape = self.shape;
        let rates = self.tapes.rates.eval_interval(x);
        let n = self.tapes.n;
        let mut m = MidRad::point(parts[0].clone());
        let mut m_dot = MidRad::point(DMatrix::zeros(n, n));
        for (s, &i) in shape.states.iter().enumerate() {
            let (c, h) = (shape.centre[s], shape.half[s]);
            let [lo, hi] = b[i];
            // ξ = (x − c)/h over [lo, hi], the rounding of the centre's offset in the radius
            let mid = (0.5 * (lo + hi) - c) / h;
            let rad = 0.5 * (hi - lo) / h
                + 4.0 * UNIT_ROUNDOFF * ((lo.abs() + hi.abs() + c.abs()) / h + mid.abs())
                + f64::MIN_POSITIVE;
            let p = MidRad::point(parts[s + 1].clone());
            m = m.add(&p.scale_interval(mid, rad));
            let (dm, dr) = divide(interval_mid_rad(rates[i])?, h);
            m_dot = m_dot.add(&p.scale_interval(dm, dr));
        }
        Some((m, m_dot))
    }

    /// The box's centre, its `ξ` and its interval arguments.
    fn centre_of(&self, b: &[[f64; 2]]) -> (Vec<[f64; 2]>, Vec<f64>, Vec<Interval>) {
        let centre: Vec<[f64; 2]> = b.iter().map(|[lo, hi]| [0.5 * (lo + hi); 2]).collect();
        let point: Vec<f64> = centre.iter().map(|[c, _]| *c).collect();
        let x = self.box_arguments(&centre);
        (centre, self.shape.xi(&point), x)
    }

    /// What both tests of box `b` need, computed once per box: the frame of `M` at its
    /// centre and the enclosures of `M`, `Ṁ` and `J` (the Jacobian's `enclosure`) on it.
    pub(super) fn affine_box(
        &self,
        (b, x): (&[[f64; 2]], &[Interval]),
        enclosure: &[Interval],
        parts: &[DMatrix<f64>],
    ) -> Option<AffineBox> {
        let n = self.tapes.n;
        let (_, xi_centre, _) = self.centre_of(b);
        let frame = MetricInFrame::new(parts, &xi_centre)?;
        let (m, m_dot) = self.metric_on((b, x), parts)?;
        let j = mid_rad(enclosure, n, n)?;
        Some(AffineBox { frame, m, m_dot, j })
    }

    /// `T ᵀ·∂Φ/∂xₖ·T` over enclosures of `M` (as `G = TᵀM`), `J` and `Hₖ` (module docs).
    fn derivative_in_frame(
        &self,
        k: usize,
        (frame, g): (&MetricInFrame, &MidRad),
        (j, h_k): (&MidRad, &MidRad),
        lambda: f64,
    ) -> MidRad {
        let shape = self.shape;
        let t = &frame.t;
        let gh = g.mul(h_k).mul(t);
        let mut d = gh.add(&gh.transpose());
        for (s, &i) in shape.states.iter().enumerate() {
            let h = shape.half[s];
            let (jm, jr) = divide((j.mid[(i, k)], j.rad[(i, k)]), h);
            d = d.add(&frame.p_s[s].scale_interval(jm, jr));
            if i == k {
                let gj = frame.g_s[s].mul(j).mul(t);
                let own = gj
                    .add(&gj.transpose())
                    .add(&frame.p_s[s].scale(2.0 * lambda));
                d = d.add(&own.scale_interval(1.0 / h, 2.0 * UNIT_ROUNDOFF / h));
            }
        }
        d
    }

    /// The centred test of box `b` for the affine metric (module docs): at each of the
    /// box's `2ⁿ` vertices, `Φ(c) + Σₖ ±rₖ·Dₖ` with the enclosure of `Φ(c)`, the mean-value
    /// remainder `Σₖ |∂Φ/∂xₖ(box) − Dₖ|·rₖ` and the vertex sum's rounding as one radius,
    /// each vertex by a verified Cholesky of its negation. Also says which side adds most
    /// to the remainder.
    pub(super) fn affine_vertices_prove(
        &self,
        (b, x): (&[[f64; 2]], &[Interval]),
        continuous: bool,
        (parts, on_box): (&[DMatrix<f64>], &AffineBox),
        lambda: f64,
    ) -> VertexTest {
        let n = self.tapes.n;
        let none = VertexTest {
            proved: false,
            split: None,
        };
        if n > super::MAX_VERTEX_STATES || !continuous {
            return none;
        }
        let (centre, _, at_centre) = self.centre_of(b);
        let (frame, m_b, jb) = (&on_box.frame, &on_box.m, &on_box.j);
        let Some((m_c, m_dot_c)) = self.metric_on((&centre, &at_centre), parts) else {
            return none;
        };
        let (Some(jc), Some(hc), Some(hb)) = (
            mid_rad(&self.tapes.jacobian.eval_interval(&at_centre), n, n),
            mid_rad(&self.tapes.slopes.eval_interval(&at_centre), n * n, n),
            mid_rad(&self.tapes.slopes.eval_interval(x), n * n, n),
        ) else {
            return none;
        };
        let a0 = condition_in_frame(&frame.t, &m_c, &m_dot_c, &jc, lambda);
        let r: Vec<f64> = b
            .iter()
            .zip(&centre)
            .map(|([lo, hi], [c, _])| (hi - c).max(c - lo) * (1.0 + 4.0 * UNIT_ROUNDOFF))
            .collect();
        let slope = |k: usize, m: &MidRad| MidRad {
            mid: DMatrix::from_fn(n, n, |i, j| m.mid[(i * n + j, k)]),
            rad: DMatrix::from_fn(n, n, |i, j| m.rad[(i * n + j, k)]),
        };
        let (g_c, g_b) = (frame.t.transpose().mul(&m_c), frame.t.transpose().mul(m_b));
        let mut d = Vec::with_capacity(n);
        let mut remainder = Vec::with_capacity(n);
        for k in 0..n {
            let at_c = self.derivative_in_frame(k, (frame, &g_c), (&jc, &slope(k, &hc)), lambda);
            let on_b = self.derivative_in_frame(k, (frame, &g_b), (jb, &slope(k, &hb)), lambda);
            remainder.push(round_up(
                ((&on_b.mid - &at_c.mid).abs() + &on_b.rad) * r[k],
                3,
            ));
            d.push(at_c.mid);
        }
        let split = (0..n).max_by(|&a, &b| remainder[a].norm().total_cmp(&remainder[b].norm()));
        // one radius for every vertex: Φ(c)'s, the remainder, and the rounding of the
        // vertex sum and of its symmetric part, bounded through |Φ(c)| + Σ rₖ|Dₖ|
        let mut abs = a0.mid.abs();
        let mut rad = a0.rad.clone();
        for k in 0..n {
            abs += d[k].abs() * r[k];
            rad += &remainder[k];
        }
        let rad = round_up(rad + &abs * gamma(2 * n + 4), 2 * n + 4);
        let sym_rad = round_up((&rad + rad.transpose()) * 0.5, 2);
        let extra = sym_rad.norm() * (1.0 + 2.0 * (sym_rad.len() as f64 + 4.0) * UNIT_ROUNDOFF);
        let proved = (0..1usize << n).all(|v| {
            let mut x = a0.mid.clone();
            for (k, dk) in d.iter().enumerate() {
                let sign = if v >> k & 1 == 1 { 1.0 } else { -1.0 };
                x += dk * (sign * r[k]);
            }
            let q = -(&x + x.transpose()) * 0.5;
            matches!(prove_positive_definite(&q, extra), PdOutcome::Proved { .. })
        });
        VertexTest { proved, split }
    }
}

#[cfg(test)]
mod tests {
    use super::super::{Judge, LoopSetup, certify, tests::depth_box_shrunk};
    use super::*;

    /// A metric with zero slopes is the constant one: the affine tests, with their frame
    /// per box and their enclosures of `M` and `Ṁ`, prove what the constant tests prove.
    #[test]
    fn with_zero_slopes_the_affine_tests_prove_the_constant_metrics_box() {
        let s = depth_box_shrunk(10.0);
        let c = certify(&s).unwrap();
        assert_eq!(c.status, "proved");
        let mut s_u = s.clone();
        s_u.spec.certificate.as_mut().unwrap().metric_states = Some(vec!["u".into()]);
        let setup = LoopSetup::new(&s_u).unwrap();
        let problem = setup.problem();
        let n = setup.chosen.len();
        let p = DMatrix::from_row_slice(n, n, &c.metric);
        let parts = vec![p, DMatrix::zeros(n, n)];
        assert!(definite_on_box(&parts));
        let lambda = c.proved_rate.unwrap();
        let out = problem.branch_and_bound(
            &setup.bounds,
            (&parts, Judge::Affine(&parts)),
            lambda,
            20 * c.boxes_proved,
        );
        assert!(out.failure.is_none(), "{} boxes proved", out.proved);
    }

    #[test]
    fn a_metric_definite_at_the_cubes_vertices_is_proved_and_one_that_is_not_is_refused() {
        let p0 = DMatrix::identity(2, 2) * 2.0;
        let p1 = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, -1.0]);
        // 2I ± diag(1, −1): definite at both vertices
        assert!(definite_on_box(&[p0.clone(), p1.clone()]));
        // 2I ± 3·diag(1, −1): −1 on the diagonal at each vertex
        assert!(!definite_on_box(&[p0.clone(), p1.clone() * 3.0]));
        // the condition number over the vertices: eigenvalues 1 and 3 → 3
        let c = condition_on_box(&[p0, p1]).unwrap();
        assert!((c - 3.0).abs() < 1e-12, "{c}");
    }
}
