"""The Python package's speed: kernels against CasADi in the same process, and a
simulation against the command line.

The baseline is the REMUS plant right-hand side (eqs (11)-(12)) written by hand in
CasADi from `models/remus.toml` (an independent oracle: its values are checked against
`auv`'s generated kernel to 1e-12 before anything is timed). Timed, best of five:

- one call: CasADi from numpy and from its own `DM` (conversion excluded), `auv` from numpy;
- a batch of N states: CasADi's `Function.map(N)` (interpreted SX virtual machine) from
  numpy and from `DM`, its JIT-compiled map (`compiler: shell`, gcc -O3) from `DM`, and
  `map(N, "thread", 2)`; `auv` with 1 and 2 threads from numpy.

Then `auv.simulate("paper-adaptive")` against `auv simulate paper-adaptive` (the CLI
binary given by `--cli`, or `auv` on PATH), best of three each: the whole call / process,
and the integration alone (`summary.wall_time_seconds`, measured the same way by both).

    pip install casadi      # into the environment that has `auv`
    python python/bench.py [--states 200000] [--cli target/release/auv]

Prints the tables (µs per state / per call and the ratios CasADi / auv; seconds and the
ratio Python / CLI).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from typing import Any, Callable, Dict, List

import numpy as np

# run as `python python/bench.py`: import the installed package, not the source folder
# next to this script
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != os.path.dirname(os.path.abspath(__file__))]
import auv  # noqa: E402


def casadi_plant_rhs(theta: Dict[str, float]) -> Any:
    """REMUS `[η̇; v̇]` in CasADi (models/remus.toml: diagonal M, C of eq (17), quadratic D,
    restoring G of eq (19), the current τ_c of eqs (20)-(21))."""
    import casadi as ca

    eta = ca.SX.sym("eta", 6)
    nu = ca.SX.sym("nu", 6)
    tau = ca.SX.sym("tau", 6)
    p = ca.SX.sym("params", 22)
    names = list(theta)
    th = {n: p[i] for i, n in enumerate(names)}
    phi, tht, psi = eta[3], eta[4], eta[5]
    cf, sf, ct, st, cp, sp = ca.cos(phi), ca.sin(phi), ca.cos(tht), ca.sin(tht), ca.cos(psi), ca.sin(psi)
    R = ca.vertcat(
        ca.horzcat(cp * ct, -sp * cf + cp * st * sf, sp * sf + cp * cf * st),
        ca.horzcat(sp * ct, cp * cf + sf * st * sp, -cp * sf + st * sp * cf),
        ca.horzcat(-st, ct * sf, ct * cf),
    )
    T = ca.vertcat(
        ca.horzcat(1, sf * st / ct, cf * st / ct),
        ca.horzcat(0, cf, -sf),
        ca.horzcat(0, sf / ct, cf / ct),
    )
    u, v, w, pp, q, r = (nu[i] for i in range(6))
    m = [th[f"m{i}{i}"] for i in range(1, 7)]
    d = [th[f"d{i}{i}"] for i in range(1, 7)]
    C = ca.vertcat(
        ca.horzcat(0, 0, 0, 0, m[2] * w, -m[1] * v),
        ca.horzcat(0, 0, 0, -m[2] * w, 0, m[0] * u),
        ca.horzcat(0, 0, 0, m[1] * v, -m[0] * u, 0),
        ca.horzcat(0, m[2] * w, -m[1] * v, 0, m[5] * r, -m[4] * q),
        ca.horzcat(-m[2] * w, 0, m[0] * u, -m[5] * r, 0, m[3] * pp),
        ca.horzcat(m[1] * v, -m[0] * u, 0, m[4] * q, -m[3] * pp, 0),
    )
    Dv = ca.vertcat(*[d[i] * ca.fabs(nu[i]) * nu[i] for i in range(6)])
    wb, bx, by, bz = th["neg_wb"], th["bx"], th["by"], th["bz"]
    G = ca.vertcat(
        -wb * st,
        wb * ct * sf,
        wb * ct * cf,
        -by * ct * cf + bz * ct * sf,
        bz * st + bx * ct * cf,
        -bx * ct * sf - by * st,
    )
    tc = ca.vertcat(*[th[f"tc{i}"] for i in range(1, 7)])
    tau_c = ca.vertcat(R.T @ tc[:3], R.T @ tc[3:])
    accel = ca.vertcat(*[(tau - C @ nu - Dv - G - tau_c)[i] / m[i] for i in range(6)])
    rhs = ca.vertcat(R @ nu[:3], T @ nu[3:], accel)
    return ca.Function("plant_rhs", [eta, nu, tau, p], [rhs])


def best(f: Callable[[], Any], repeat: int = 5, number: int = 1) -> float:
    times: List[float] = []
    for _ in range(repeat):
        start = time.perf_counter()
        for _ in range(number):
            f()
        times.append((time.perf_counter() - start) / number)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description="auv kernels against CasADi from Python")
    parser.add_argument("--states", type=int, default=200_000)
    parser.add_argument("--cli", default=shutil.which("auv"), help="the auv binary to compare simulate with")
    args = parser.parse_args()
    import casadi as ca

    remus = auv.Model("remus")
    theta = remus.theta
    rng = np.random.default_rng(1)
    n = args.states
    eta = rng.uniform(-0.5, 0.5, (n, 6))
    nu = rng.uniform(-1.0, 1.0, (n, 6))
    tau = rng.uniform(-10.0, 10.0, (n, 6))
    f = casadi_plant_rhs(remus.parameters)

    ours = remus.plant_rhs(eta, nu, tau, theta)
    fm = f.map(n)
    theirs = np.asarray(fm(eta.T, nu.T, tau.T, np.tile(theta, (n, 1)).T)).T
    err = float(np.max(np.abs(ours - theirs) / (1.0 + np.abs(ours))))
    assert err < 1e-12, f"CasADi and auv disagree: {err:.3e}"

    rows = []
    e0, n0, t0 = eta[0].copy(), nu[0].copy(), tau[0].copy()
    one = best(lambda: remus.plant_rhs(e0, n0, t0, theta), number=20000)
    ca_one = best(lambda: np.asarray(f(e0, n0, t0, theta)), number=5000)
    dm_one = [ca.DM(x) for x in (e0, n0, t0, theta)]
    ca_one_dm = best(lambda: f(*dm_one), number=5000)
    rows.append(("one call, numpy in/out", ca_one, one))
    rows.append(("one call, CasADi DM in/out", ca_one_dm, one))
    th_b = np.tile(theta, (n, 1)).T
    et, nt, tt = eta.T.copy(), nu.T.copy(), tau.T.copy()
    dm = [ca.DM(x) for x in (et, nt, tt, th_b)]
    auv1 = best(lambda: remus.plant_rhs(eta, nu, tau, theta), repeat=3) / n
    auv2 = best(lambda: remus.plant_rhs(eta, nu, tau, theta, threads=2), repeat=3) / n
    rows.append((f"map({n}), numpy in/out", best(lambda: np.asarray(fm(et, nt, tt, th_b)), repeat=3) / n, auv1))
    rows.append((f"map({n}), DM in/out", best(lambda: fm(*dm), repeat=3) / n, auv1))
    try:
        jit = ca.Function("jit", f.sx_in(), [f(*f.sx_in())], {"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O3"]}})
        fj = jit.map(n)
        rows.append((f"JIT map({n}), DM in/out", best(lambda: fj(*dm), repeat=3) / n, auv1))
    except RuntimeError as e:
        print(f"no CasADi JIT here ({str(e).splitlines()[0]})")
    try:
        fm2 = f.map(n, "thread", 2)
        rows.append((f"map({n}, thread, 2) vs 2 threads", best(lambda: fm2(*dm), repeat=3) / n, auv2))
    except RuntimeError as e:
        print(f"no threaded CasADi map here ({str(e).splitlines()[0]})")

    print(f"plant_rhs (REMUS), agreement max rel {err:.1e}; CasADi {ca.__version__}, auv {auv.__version__}")
    print(f"{'':28} {'CasADi µs':>10} {'auv µs':>10} {'CasADi/auv':>11}")
    for name, c, a in rows:
        print(f"{name:28} {c * 1e6:10.3f} {a * 1e6:10.3f} {c / a:10.1f}×")
    if args.cli:
        simulate_against_cli(args.cli)
    else:
        print("no `auv` binary (--cli): simulate not compared")


def simulate_against_cli(cli: str) -> None:
    """`auv.simulate` against the CLI on the paper's adaptive run, best of three."""
    py_total, py_integrate, cli_total, cli_integrate = [], [], [], []
    for _ in range(3):
        start = time.perf_counter()
        run = auv.simulate("paper-adaptive")
        py_total.append(time.perf_counter() - start)
        py_integrate.append(run.summary["wall_time_seconds"])
        with tempfile.TemporaryDirectory() as out:
            start = time.perf_counter()
            subprocess.run([cli, "simulate", "paper-adaptive", "--out", out], check=True, capture_output=True)
            cli_total.append(time.perf_counter() - start)
            import json

            with open(f"{out}/summary.json") as f:
                cli_integrate.append(json.load(f)["wall_time_seconds"])
    print(f"\nsimulate paper-adaptive (100 s, 10 001 rows), best of 3; CLI: {cli}")
    print(f"{'':34} {'Python s':>9} {'CLI s':>9} {'Python/CLI':>11}")
    for name, p, c in (
        ("whole call / whole process", min(py_total), min(cli_total)),
        ("integration (wall_time_seconds)", min(py_integrate), min(cli_integrate)),
    ):
        print(f"{name:34} {p:9.3f} {c:9.3f} {p / c:10.2f}×")


if __name__ == "__main__":
    main()
