//! The identifiable parameterisation (`[adaptive] parameterisation = "identifiable"`):
//! the same closed loop as the paper's full parameterisation, with a memory `Z` that is
//! non-singular where the full one is singular, and estimates of the identifiable
//! combination whatever the true values.

fn scenario(extra: &str) -> sim::Scenario {
    sim::Scenario::from_str(
        &format!(
            "base = \"paper-adaptive\"\nduration = 30.0\n[metrics]\nsettle_time = 20.0\n{extra}"
        ),
        "identifiable.toml",
    )
    .unwrap()
}

/// Index of the merged parameter in the identifiable REMUS.
fn merged_index(s: &sim::Scenario) -> usize {
    s.model()
        .layout()
        .theta_names
        .iter()
        .position(|n| n == "neg_wb_plus_tc3")
        .expect("the identifiable REMUS merges neg_wb and tc3")
}

#[test]
fn the_reduced_loop_tracks_like_the_full_one_and_its_memory_is_not_singular() {
    let full = sim::simulate(&scenario("")).unwrap();
    let s = scenario("[adaptive]\nparameterisation = \"identifiable\"\n");
    assert_eq!(s.model().name(), "remus_identifiable");
    assert!(
        s.model().compiled(),
        "the build generates the identifiable REMUS"
    );
    let reduced = sim::simulate(&s).unwrap();
    // the same closed loop: η and v agree to integration accuracy at every row
    let cols = [
        "x", "y", "z", "phi", "theta", "psi", "u", "v", "w", "p", "q", "r",
    ];
    for c in cols {
        let (a, b) = (full.column(c).unwrap(), reduced.column(c).unwrap());
        assert_eq!(a.len(), b.len());
        let worst = a
            .iter()
            .zip(&b)
            .map(|(x, y)| (x - y).abs() / (1.0 + x.abs()))
            .fold(0.0f64, f64::max);
        assert!(worst < 1e-6, "{c}: {worst:e}");
    }
    // the merged estimate is the full law's sum of the two
    let sum: Vec<f64> = full
        .column("hat_neg_wb")
        .unwrap()
        .iter()
        .zip(full.column("hat_tc3").unwrap())
        .map(|(a, b)| a + b)
        .collect();
    let merged = reduced.column("hat_neg_wb_plus_tc3").unwrap();
    let worst = sum
        .iter()
        .zip(&merged)
        .map(|(a, b)| (a - b).abs() / (1.0 + a.abs()))
        .fold(0.0f64, f64::max);
    assert!(worst < 1e-6, "{worst:e}");
    // Z: singular (round-off) in the full parameterisation, not in the reduced one
    let (af, ar) = (
        full.summary.adaptive.as_ref().unwrap(),
        reduced.summary.adaptive.as_ref().unwrap(),
    );
    let rel = |a: &sim::run::AdaptiveSummary| {
        a.lambda_min_z_final / a.final_z_eigenvalues.last().unwrap()
    };
    assert!(rel(af).abs() < 1e-14, "full: {:e}", rel(af));
    assert!(rel(ar) > 1e-12, "reduced: {:e}", rel(ar));
    assert!(rel(ar) > 1e3 * rel(af).abs().max(f64::EPSILON * 1e-3));
    assert_eq!(ar.structural_null_directions, 0);
    assert_eq!(ar.combinations, ["neg_wb_plus_tc3 = neg_wb + tc3"]);
    assert!(af.combinations.is_empty());
    assert_eq!(af.structural_null_directions, 1);
}

#[test]
fn the_merged_parameter_converges_to_its_true_value_when_the_paper_coincidence_is_broken() {
    // a vertical current tc3 = 2 instead of 8: the full law cannot tell neg_wb = 8 from
    // tc3 = 2; the reduced one estimates neg_wb + tc3 = 10
    let s = sim::Scenario::from_str(
        "base = \"paper-adaptive\"\n[plant]\ntc3 = 2.0\n[adaptive]\nparameterisation = \"identifiable\"\n",
        "tc3.toml",
    )
    .unwrap();
    let i = merged_index(&s);
    assert_eq!(s.theta_true()[i], 10.0);
    let run = sim::simulate(&s).unwrap();
    let p = &run.summary.adaptive.as_ref().unwrap().parameters[i];
    assert!(p.final_error < 0.01, "{p:?}");
}

#[test]
fn gains_and_estimates_can_be_given_for_either_parameterisation() {
    // a reduced-length list is taken as it is; numbers and file-length lists are mapped
    let s = scenario(
        "[adaptive]\nparameterisation = \"identifiable\"\ngamma = 100.0\nk_theta = 500.0\n",
    );
    let a = s.adaptive().unwrap();
    let i = merged_index(&s);
    assert_eq!(a.gamma.len(), 21);
    assert_eq!((a.gamma[i], a.k_theta[i]), (200.0, 500.0));
    assert_eq!(a.gamma[0], 100.0);
    let list: Vec<String> = (0..21).map(|k| format!("{}.0", k + 1)).collect();
    let s = scenario(&format!(
        "[adaptive]\nparameterisation = \"identifiable\"\ngamma = [{l}]\nk_theta = [{l}]\n",
        l = list.join(", ")
    ));
    assert_eq!(s.adaptive().unwrap().gamma[i], (i + 1) as f64);
    let err = sim::Scenario::from_str(
        "base = \"paper-adaptive\"\n[adaptive]\nparameterisation = \"reduced\"\n",
        "bad.toml",
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("bad.toml") && err.contains("adaptive.parameterisation"),
        "{err}"
    );
}

#[test]
fn the_designed_excitation_raises_lambda_min_and_respects_its_bounds() {
    let s = sim::Scenario::from_str(
        "base = \"paper-adaptive\"\nduration = 40.0\n[metrics]\nsettle_time = 30.0\n",
        "short.toml",
    )
    .unwrap();
    let opts = verify::excite::ExciteOptions {
        frequencies: Some(vec![0.3, 3.0]),
        amplitudes: Some([1.0, 1.0, 1.0, 0.5, 0.2, 0.2]),
        ..Default::default()
    };
    let r = verify::excite::design(&s, &opts).unwrap();
    assert_eq!(r.candidates.len(), 12);
    assert_eq!(r.model, "remus_identifiable");
    // the SDP is re-checked like every other: a usable status and a verified value
    assert!(
        verify::sdp::status_usable(&r.design.status),
        "{}",
        r.design.status
    );
    let proved = r.design_lambda_verified.expect("verified lower bound");
    assert!(
        proved > 0.0 && proved <= r.design.t * (1.0 + 1e-6),
        "{proved} vs {}",
        r.design.t
    );
    assert!((r.design.weights.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    assert!(r.design.weights.iter().all(|w| *w >= 0.0));
    // rejected candidates get no weight; the design raises λ_min(Z(T))
    assert!(r.candidates.iter().all(|c| c.admissible || c.weight == 0.0));
    assert!(
        r.lambda_min_z_after > 10.0 * r.lambda_min_z_before,
        "{} → {}",
        r.lambda_min_z_before,
        r.lambda_min_z_after
    );
    // and stays in the region (or within what the unexcited run reaches anyway)
    let layout = s.model().layout();
    for i in 0..6 {
        assert!(r.velocity_bound[i] >= layout.velocity_max[i]);
        assert!(
            r.design_max_abs_velocity[i] <= r.velocity_bound[i],
            "axis {i}: {} > {}",
            r.design_max_abs_velocity[i],
            r.velocity_bound[i]
        );
    }
    assert!(r.design_max_abs_pitch <= r.pitch_bound && r.pitch_bound >= layout.theta_max);
    // the written scenario runs as it is
    let again = sim::Scenario::from_str(&r.scenario_toml, "designed.toml").unwrap();
    assert_eq!(again.model().name(), "remus_identifiable");
}
