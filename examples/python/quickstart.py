"""Quickstart: the toolkit from Python.

Loads the REMUS model, evaluates a generated kernel on a batch of states, simulates the
paper's adaptive controller, plots it (when matplotlib is installed) and certifies the
ideal controller's contraction rate λ1. Run from anywhere after `pip install ./python`:

    python examples/python/quickstart.py [--out DIR]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

import auv


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/python", help="folder for the figure")
    parser.add_argument("--duration", type=float, default=100.0, help="simulated seconds")
    args = parser.parse_args()

    remus = auv.Model("remus")
    print(remus)
    rhs = remus.kernels["plant_rhs"]
    print(rhs.__doc__)

    # the plant's right-hand side on 100 000 random states of the certified region
    rng = np.random.default_rng(0)
    n = 100_000
    eta = rng.uniform(-0.5, 0.5, (n, 6))
    nu = rng.uniform(-0.5, 0.5, (n, 6))
    tau = np.array([10.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    start = time.perf_counter()
    xdot = rhs(eta, nu, tau, remus.theta, threads=2)
    per_state = (time.perf_counter() - start) / n
    print(f"plant_rhs on {n} states: shape {xdot.shape}, {per_state * 1e9:.0f} ns per state")

    run = auv.simulate({"base": "paper-adaptive", "duration": args.duration}, progress=True)
    print(run)
    assert run.theta_hat is not None
    final = dict(zip(run.parameter_names, run.theta_hat[-1]))
    true = remus.parameters
    print("final estimates: " + ", ".join(f"{k} {final[k]:.3g} (true {true[k]:.3g})" for k in ("m11", "d11", "bx")))

    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib is not installed: no figure")
    else:
        os.makedirs(args.out, exist_ok=True)
        fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
        error = np.linalg.norm(run.eta[:, :3] - run.eta_d[:, :3], axis=1)
        ax1.semilogy(run.t, error)
        ax1.set_ylabel("|p − p_d| [m]")
        ax2.plot(run.t, run.theta_hat[:, :6])
        ax2.set_ylabel("θ̂ (inertia)")
        ax2.set_xlabel("t [s]")
        path = os.path.join(args.out, "paper-adaptive.png")
        fig.savefig(path, dpi=120)
        print(f"wrote {path}")

    cert = auv.certify("paper-ideal")
    print(cert)
    print(f"λ1 = {cert.certified_rate:.6g} 1/s, proved: {cert.proved}")


if __name__ == "__main__":
    main()
