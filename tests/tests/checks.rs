//! `auv check` on deliberately broken models: each failed property is named with the
//! entry or sample that fails it; identifiability findings are warnings, not failures.

use codegen::Model;

fn remus() -> String {
    std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/remus.toml"),
    )
    .unwrap()
}

fn failed(text: &str) -> Vec<(String, String)> {
    let m = Model::from_str(text, "broken.toml").unwrap();
    let r = verify::check::check_model(&m, 0);
    r.properties
        .into_iter()
        .filter(|p| !p.passed)
        .map(|p| (p.name, p.detail))
        .collect()
}

#[test]
fn the_default_model_passes_with_one_identifiability_warning() {
    let m = Model::from_str(&remus(), "remus.toml").unwrap();
    let r = verify::check::check_model(&m, 0);
    assert!(r.all_passed(), "{}", r.to_text());
    assert_eq!(r.regressor_rank, (21, 22));
    assert_eq!(r.unidentifiable.len(), 1);
    assert!(r.unidentifiable[0].symbolic.is_some());
}

#[test]
fn a_non_skew_coriolis_matrix_is_reported_with_its_entries() {
    let bad = remus().replacen(
        "[0, 0, 0, 0, \"m33*w\", \"-m22*v\"]",
        "[0, 0, 0, 0, \"m33*w\", \"m22*v\"]",
        1,
    );
    let f = failed(&bad);
    let c = f
        .iter()
        .find(|(n, _)| n.starts_with("C(v)"))
        .expect("C fails");
    assert!(c.1.contains("(0,5)"), "{}", c.1);
}

#[test]
fn the_printed_rotation_of_eq_14_is_rejected() {
    // eq (14) as printed: R12 = −sψcθ + cψsθsφ, R13 = sψsθ + cψcθsφ, R22 = cψcθ + sφsθsψ, R23 = −cψsθ + sθsψcφ
    let bad = remus()
        .replace(
            "R12 = \"-spsi*cphi + cpsi*stheta*sphi\"",
            "R12 = \"-spsi*ctheta + cpsi*stheta*sphi\"",
        )
        .replace(
            "R13 = \"spsi*sphi + cpsi*cphi*stheta\"",
            "R13 = \"spsi*stheta + cpsi*ctheta*sphi\"",
        )
        .replace(
            "R22 = \"cpsi*cphi + sphi*stheta*spsi\"",
            "R22 = \"cpsi*ctheta + sphi*stheta*spsi\"",
        )
        .replace(
            "R23 = \"-cpsi*sphi + stheta*spsi*cphi\"",
            "R23 = \"-cpsi*stheta + stheta*spsi*cphi\"",
        );
    let f = failed(&bad);
    let r = f
        .iter()
        .find(|(n, _)| n.starts_with("R orthogonal"))
        .expect("R fails");
    assert!(r.1.contains("max |RᵀR − I|"), "{}", r.1);
}

#[test]
fn negative_damping_fails_on_the_box() {
    let bad = remus().replace("d11 = \"-X_uu\"", "d11 = \"X_uu\"");
    let f = failed(&bad);
    assert!(
        f.iter().any(|(n, d)| n.starts_with("D(v)")
            && d.contains("at abs(v) = [3.0, 0.0, 0.0, 0.0, 0.0, 0.0] (violated")),
        "{f:?}"
    );
}

fn model_file(name: &str) -> String {
    std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../models/{name}.toml")),
    )
    .unwrap()
}

#[test]
fn rotational_added_mass_and_rigid_inertia_are_named_as_their_sums() {
    // the BlueROV2 model with I_g and the rotational added mass identified separately
    let split = model_file("bluerov2")
        .replace(
            "\"m\", \"I4\", \"I5\", \"I6\",",
            "\"m\", \"Ix\", \"Iy\", \"Iz\", \"ma4\", \"ma5\", \"ma6\",",
        )
        .replace(
            "diagonal = [\"I4\", \"I5\", \"I6\"]",
            "diagonal = [\"Ix\", \"Iy\", \"Iz\"]",
        )
        .replace(
            "\"ma1\", \"ma2\", \"ma3\", 0, 0, 0]",
            "\"ma1\", \"ma2\", \"ma3\", \"ma4\", \"ma5\", \"ma6\"]",
        )
        .replace("I4 = \"Ix - K_pdot\"", "ma4 = \"-K_pdot\"")
        .replace("I5 = \"Iy - M_qdot\"", "ma5 = \"-M_qdot\"")
        .replace("I6 = \"Iz - N_rdot\"", "ma6 = \"-N_rdot\"");
    let m = Model::from_str(&split, "split.toml").unwrap();
    let r = verify::check::check_model(&m, 0);
    assert_eq!(r.regressor_rank, (21, 24), "{}", r.to_text());
    let named: Vec<&str> = r
        .unidentifiable
        .iter()
        .map(|u| {
            u.symbolic
                .as_deref()
                .expect("every direction proved symbolically")
        })
        .collect();
    for sum in ["`Ix + ma4`", "`Iy + ma5`", "`Iz + ma6`"] {
        assert!(named.iter().any(|n| n.contains(sum)), "{sum} in {named:?}");
    }
    // the shipped model lumps them and is fully identifiable
    let m = Model::from_str(&model_file("bluerov2"), "bluerov2.toml").unwrap();
    let r = verify::check::check_model(&m, 0);
    assert!(r.all_passed(), "{}", r.to_text());
    assert_eq!(r.regressor_rank, (21, 21));
    assert!(r.unidentifiable.is_empty());
    let act = r
        .properties
        .iter()
        .find(|p| p.id == "actuators_span_6dof")
        .expect("the thrusters are checked");
    assert!(
        act.passed && act.detail.contains("8 actuators, T has rank 6"),
        "{}",
        act.detail
    );
}

#[test]
fn a_null_direction_that_is_not_a_proportional_pair_is_found_numerically() {
    // surge damping e1 + e3, sway damping e2 + e3: column(e3) = column(e1) + column(e2),
    // and no two columns are proportional
    let toy = model_file("toy")
        .replace("lin = 0.5", "lin = 0.5\ne1 = 0.3\ne2 = 0.2\ne3 = 0.1")
        .replace(
            "parameters = [\"m11\", \"inertia_rot\", \"d11\", \"neg_wb\"]",
            "parameters = [\"m11\", \"inertia_rot\", \"d11\", \"neg_wb\", \"e1\", \"e2\", \"e3\"]",
        )
        .replace(
            "damping = { diagonal = [\"d11*abs(u)\", \"d11*abs(v)\"",
            "damping = { diagonal = [\"(e1 + e3)*abs(u)\", \"(e2 + e3)*abs(v)\"",
        );
    let m = Model::from_str(&toy, "toy3.toml").unwrap();
    let r = verify::check::check_model(&m, 0);
    assert_eq!(
        r.regressor_rank.1 - r.regressor_rank.0,
        1,
        "{}",
        r.to_text()
    );
    let u = &r.unidentifiable[..];
    assert_eq!(u.len(), 1, "{}", r.to_text());
    assert!(u[0].symbolic.is_none(), "found numerically, and said so");
    let names: Vec<&str> = u[0].combination.iter().map(|c| c.0.as_str()).collect();
    assert_eq!(names.len(), 3, "{names:?}");
    for n in ["e1", "e2", "e3"] {
        assert!(names.contains(&n), "{names:?}");
    }
    assert!(u[0].relative_singular_value < 1e-12);
}
