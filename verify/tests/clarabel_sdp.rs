//! Clarabel's own basic SDP fixture (its `tests/basic_sdp.rs`: minimize ½‖x‖² with
//! `b − x ∈ S³₊` in svec form), solved through the pure-Rust LAPACK shim, against the
//! reference solution to 1e-6; and the primal-infeasible variant reports its status.

use clarabel::algebra::*;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};

type Problem = (
    CscMatrix<f64>,
    Vec<f64>,
    CscMatrix<f64>,
    Vec<f64>,
    Vec<SupportedConeT<f64>>,
);

fn data() -> Problem {
    (
        CscMatrix::identity(6),
        vec![0.0; 6],
        CscMatrix::identity(6),
        vec![-3., 1., 4., 1., 2., 5.],
        vec![SupportedConeT::PSDTriangleConeT(3)],
    )
}

#[test]
fn basic_sdp_matches_the_reference_solution() {
    lapack_shim::link();
    let (p, c, a, b, cones) = data();
    let refsol = [
        -3.0729833267361095,
        0.3696004167288786,
        -0.022226685581313674,
        0.31441213129613066,
        -0.026739700851545107,
        -0.016084530571308823,
    ];
    let refobj = 4.840076866013861;
    let mut solver =
        DefaultSolver::new(&p, &c, &a, &b, &cones, DefaultSettings::default()).unwrap();
    solver.solve();
    assert_eq!(solver.solution.status, SolverStatus::Solved);
    let dist: f64 = solver
        .solution
        .x
        .iter()
        .zip(refsol)
        .map(|(x, r)| (x - r).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(dist <= 1e-6, "distance {dist}");
    assert!(
        (solver.solution.obj_val - refobj).abs() <= 1e-6,
        "{}",
        solver.solution.obj_val
    );
}

#[test]
fn primal_infeasible_sdp_is_a_status_not_an_error() {
    lapack_shim::link();
    let (p, c, a, mut b, mut cones) = data();
    let mut a2 = a.clone();
    a2.negate();
    let a = CscMatrix::vcat(&a, &a2).unwrap();
    b.extend(vec![0.0; 6]);
    cones.push(SupportedConeT::PSDTriangleConeT(3));
    let mut solver =
        DefaultSolver::new(&p, &c, &a, &b, &cones, DefaultSettings::default()).unwrap();
    solver.solve();
    assert_eq!(solver.solution.status, SolverStatus::PrimalInfeasible);
}
