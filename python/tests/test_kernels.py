"""Models and kernels from numpy: shapes, batches, threads, and refusals (ValueError)."""

import json
import math
import os

import numpy as np
import pytest

import auv

ETA = np.array([1.0, 2.0, 3.0, 0.1, 0.2, 0.3])
NU = np.array([0.5, 0.0, 0.1, 0.0, 0.0, 0.02])
TAU = np.array([10.0, 0.0, 0.0, 0.0, 0.0, 0.0])


@pytest.fixture(scope="module")
def remus() -> auv.Model:
    return auv.Model("remus")


def test_model_lists_parameters_and_kernels_with_shapes_and_docs(remus):
    assert remus.compiled and remus.name == "remus"
    assert len(remus.parameters) == 22 and "m11" in remus.parameters
    assert remus.theta.shape == (22,)
    k = remus.kernels["plant_rhs"]
    assert k.inputs == (("eta", 6), ("nu", 6), ("tau", 6), ("params", 22))
    assert k.shape == (12, 1)
    assert "eqs (11)-(12)" in k.equation and "M⁻¹" in k.summary
    assert "plant_rhs(eta[6], nu[6], tau[6], params[22])" in k.__doc__
    assert remus.kernels["inertia"].shape == (6, 6)
    assert remus.kernels["controller_regressor"].shape == (6, 22)


def test_rotation_is_orthogonal_and_matches_an_independent_formula(remus):
    phi, theta, psi = 0.3, -0.2, 1.1
    R = remus.rotation([phi, theta, psi])
    assert R.shape == (3, 3)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
    c, s = math.cos, math.sin
    rz = np.array([[c(psi), -s(psi), 0], [s(psi), c(psi), 0], [0, 0, 1]])
    ry = np.array([[c(theta), 0, s(theta)], [0, 1, 0], [-s(theta), 0, c(theta)]])
    rx = np.array([[1, 0, 0], [0, c(phi), -s(phi)], [0, s(phi), c(phi)]])
    np.testing.assert_allclose(R, rz @ ry @ rx, atol=1e-14)


def test_plant_rhs_agrees_with_the_model_matrices(remus):
    th = remus.theta
    xdot = remus.plant_rhs(ETA, NU, TAU, th)
    J = remus.kinematic_jacobian(ETA[3:])
    np.testing.assert_allclose(xdot[:6], J @ NU, rtol=1e-13, atol=1e-15)
    M = remus.inertia(th)
    rest = TAU - remus.coriolis(NU, th) @ NU - remus.damping(NU, th) @ NU
    rest -= remus.restoring(ETA[3:], th) + remus.disturbance(ETA[3:], th)
    np.testing.assert_allclose(M @ xdot[6:], rest, rtol=1e-10, atol=1e-12)


def test_a_batch_equals_row_by_row_calls_whatever_the_thread_count(remus):
    rng = np.random.default_rng(3)
    n = 257
    eta = rng.uniform(-0.5, 0.5, (n, 6))
    nu = rng.uniform(-0.5, 0.5, (n, 6))
    one = remus.plant_rhs(eta, nu, TAU, remus.theta)
    assert one.shape == (n, 12)
    for threads in (2, 3, 7):
        assert np.array_equal(remus.plant_rhs(eta, nu, TAU, remus.theta, threads=threads), one)
    for i in (0, 100, n - 1):
        assert np.array_equal(remus.plant_rhs(eta[i], nu[i], TAU, remus.theta), one[i])
    # keyword arguments, Python lists and integer arrays are taken too
    same = remus.plant_rhs(nu=nu[0].tolist(), eta=eta[0], tau=[10, 0, 0, 0, 0, 0], params=remus.theta)
    assert np.array_equal(same, one[0])
    assert remus.inertia(np.tile(remus.theta, (4, 1))).shape == (4, 6, 6)


def test_bad_input_raises_value_error_naming_kernel_and_argument(remus):
    k = remus.plant_rhs
    cases = [
        ((ETA[:5], NU, TAU, remus.theta), "argument `eta` must have 6 entries"),
        ((ETA, NU, TAU), "missing argument(s) params"),
        ((ETA, NU, TAU, remus.theta, ETA), "takes 4 arguments"),
        ((np.where(np.arange(6) == 2, np.nan, ETA), NU, TAU, remus.theta), "`eta` row 0 entry 2 is NaN"),
        ((ETA, NU, [math.inf, 0, 0, 0, 0, 0], remus.theta), "`tau` row 0 entry 0 is inf"),
        ((np.array([0, 0, 0, 0, 1.56, 0.0]), NU, TAU, remus.theta), "pitch θ = 1.56"),
        ((np.zeros((3, 6)), np.zeros((4, 6)), TAU, remus.theta), "has 4 rows, another argument has 3"),
        ((np.zeros((2, 3, 6)), NU, TAU, remus.theta), "must be 1-D"),
        ((["a"] * 6, NU, TAU, remus.theta), "not an array of numbers"),
    ]
    for args, message in cases:
        with pytest.raises(ValueError) as e:
            k(*args)
        assert message in str(e.value), (message, str(e.value))
        assert str(e.value).startswith("plant_rhs"), str(e.value)
    batch = np.zeros((5, 6))
    batch[3, 4] = -1.55
    with pytest.raises(ValueError, match="row 3: pitch"):
        remus.euler_rate(batch[:, 3:])
    with pytest.raises(ValueError, match="has no kernel `nope`"):
        remus.kernel("nope")
    with pytest.raises(ValueError, match="neither a compiled model"):
        auv.Model("no-such-model")


def test_an_uncompiled_model_file_is_interpreted_with_the_same_values(remus, tmp_path):
    text = remus.source.replace("# ", "#  ", 1)  # other bytes, same model
    path = tmp_path / "remus-copy.toml"
    path.write_text(text)
    m = auv.Model.from_file(path)
    assert not m.compiled and list(m.kernels) == list(remus.kernels)
    np.testing.assert_allclose(
        m.plant_rhs(ETA, NU, TAU, m.theta), remus.plant_rhs(ETA, NU, TAU, remus.theta), rtol=1e-12, atol=1e-14
    )
    bad = tmp_path / "bad.toml"
    bad.write_text("[model]\nname = 3\n")
    with pytest.raises(ValueError, match="bad.toml"):
        auv.Model.from_file(bad)


def test_kernels_equal_the_rust_ones_bit_for_bit():
    # written by tests/cli/main.rs (python_package_installs_and_its_tests_pass): every kernel
    # of every compiled model on three states, evaluated in Rust
    path = os.environ.get("AUV_KERNEL_REFERENCE")
    if not path:
        pytest.skip("AUV_KERNEL_REFERENCE is not set (cargo test sets it: tests/cli/main.rs)")
    with open(path) as f:
        reference = json.load(f)
    assert set(reference) == set(auv.COMPILED_MODELS)
    checked = 0
    for name, kernels in reference.items():
        model = auv.Model(name)
        assert sorted(kernels) == sorted(model.kernels)
        for kernel, cases in kernels.items():
            k = model.kernels[kernel]
            expected = [np.array([int(b, 16) for b in c["bits"]], dtype=np.uint64) for c in cases]
            for c, bits in zip(cases, expected):
                one = k(*[np.array(x) for x in c["inputs"]])
                assert np.array_equal(one.reshape(-1).view(np.uint64), bits), (name, kernel)
            batch = k(*[np.array([c["inputs"][i] for c in cases]) for i in range(len(k.inputs))], threads=2)
            assert np.array_equal(batch.reshape(len(cases), -1).view(np.uint64), np.stack(expected)), (name, kernel)
            checked += 1
    assert checked >= 3 * 30
