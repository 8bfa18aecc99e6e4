//! Accuracy of a run on every recorded output: the outputs grouped as η and v, θ̂ and τ
//! at chosen times, and the largest `|x − x_ref| / (1 + |x_ref|)` per group against a
//! reference. The measure of the accuracy study (`sim/examples/accuracy.rs`) and of the
//! outside baseline (`benches/examples/diffsol_baseline.rs`).

use crate::RunOutput;

/// Output groups η and v, θ̂, τ, each as `[time][value]` (θ̂ empty for the ideal loop).
pub type Groups = [Vec<Vec<f64>>; 3];

/// The groups of a recorded run at `times` (each must be an output time, to 1e-9 s;
/// times that are not are left out).
pub fn groups_at(r: &RunOutput, times: &[f64]) -> Groups {
    let n = r.n_cols();
    let t = r.column("t").unwrap_or_default();
    let pick = |pred: &dyn Fn(&str) -> bool| -> Vec<Vec<f64>> {
        let cols: Vec<usize> = (0..n).filter(|&j| pred(&r.columns[j])).collect();
        times
            .iter()
            .filter_map(|tt| t.iter().position(|x| (x - tt).abs() < 1e-9))
            .map(|k| cols.iter().map(|&j| r.rows[k * n + j]).collect())
            .collect()
    };
    [
        pick(&|c: &str| (1..13).any(|j| r.columns[j] == c)),
        pick(&|c: &str| c.starts_with("hat_")),
        pick(&|c: &str| c.starts_with("tau")),
    ]
}

/// Largest `|x − x_ref| / (1 + |x_ref|)` per group (η and v, θ̂, τ).
pub fn group_errors(a: &Groups, reference: &Groups) -> [f64; 3] {
    std::array::from_fn(|g| {
        a[g].iter()
            .zip(&reference[g])
            .flat_map(|(x, y)| {
                x.iter()
                    .zip(y)
                    .map(|(p, q)| (p - q).abs() / (1.0 + q.abs()))
            })
            .fold(0.0, f64::max)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_are_relative_per_group_and_the_worst_entry() {
        let a: Groups = [vec![vec![1.0, 2.0]], vec![vec![]], vec![vec![10.0]]];
        let b: Groups = [vec![vec![1.0, 2.5]], vec![vec![]], vec![vec![9.0]]];
        let e = group_errors(&a, &b);
        assert_eq!(e, [0.5 / 3.5, 0.0, 0.1]);
    }
}
