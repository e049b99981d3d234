"""`make identify-demo`: identification of the 3-DOF Gantry-Tau on synthetic data, first the
thesis's way (its 16 parameters, its 10 mm multisine of eq. 6.18), then the toolkit's
(optimized excitation, base parameters, physically consistent estimate).

The "true" machine differs from the nominal parameters by up to ±20 % (fixed seed) and has
viscous and Coulomb friction on every carriage; the measured forces carry white noise of 1 %
of each actuator's RMS force. Prints a Markdown report and writes it to
build/identify/report.md (``--out``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import gtau_runtime as gt
from gtau_runtime import identification as gid

ROOT = Path(__file__).resolve().parents[1]
FRICTION = "coulomb+viscous"


def true_machine(machine, seed: int) -> tuple[dict[str, float], dict[str, float]]:
    rng = np.random.default_rng(seed)
    inertial = {k: v * rng.uniform(0.8, 1.2) for k, v in machine.params.items()}
    inertial.update(mpcx=0.02, mpcz=-0.04)  # a platform whose centre of mass is off the TCP
    friction = {f"Fv{i + 1}": 25.0 * rng.uniform(0.8, 1.2) for i in range(machine.dof)}
    friction.update({f"Fc{i + 1}": 6.0 * rng.uniform(0.8, 1.2) for i in range(machine.dof)})
    return inertial, friction


def error_table(result: gid.IdentificationResult, wls: gid.IdentificationResult, truth: dict[str, float]) -> list[str]:
    """Each named parameter of a physical estimate against the truth, with the WLS %σ of the
    base parameter it is (the confidence the data give it); the identifiable ones first."""
    identifiable = [result.structure.names[k] for k in result.structure.base]
    confidence = dict(zip(identifiable, wls.relative_std))
    rows = ["| parameter | WLS %σ | true | estimate | error % |", "|---|---:|---:|---:|---:|"]
    for name in sorted(result.params, key=lambda n: (n not in identifiable, result.structure.names.index(n))):
        true, estimate = truth[name], result.params[name]
        error = f"{100 * (estimate - true) / abs(true):+.2f}" if true else "(true 0)"
        sigma = f"{confidence[name]:.3g}" if name in confidence else "not identifiable"
        rows.append(f"| {name} | {sigma} | {true:.5g} | {estimate:.5g} | {error} |")
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--starts", type=int, default=3, help="random starts of the excitation optimizer")
    parser.add_argument("--out", type=Path, default=ROOT / "build" / "identify" / "report.md")
    args = parser.parse_args(argv)

    machine = gt.Gantry3()
    inertial, friction = true_machine(machine, args.seed)
    truth = {**inertial, **friction}
    lines = ["# Identification of the 3-DOF Gantry-Tau on synthetic data", ""]
    lines.append(
        "True parameters: nominal ±20 %, viscous and Coulomb friction per carriage; noise 1 % of the RMS force."
    )

    # -- the thesis's situation ------------------------------------------------------------
    centre = [0.5 * sum(machine.workspace[a]) for a in "xyz"]
    t = np.arange(0.0, 20.0, 2e-3)
    thesis = gt.multisine(t, centre, (0.01, 0.01, 0.01))
    data = gid.simulate(machine, thesis.x, thesis.xd, thesis.xdd, inertial, friction, 0.01, args.seed + 1, t)
    base16 = gid.structural_base(machine)
    condition = gid.excitation.scaled_condition(base16.reduce(gid.regression(machine, data).Y))
    ols = gid.identify(machine, data, base=base16)
    negative = [e for e, v in ols.params.items() if v < 0 and not e.startswith("mpc")]
    lines += ["", "## 1. The thesis's way: 16 parameters, 10 mm multisine (eq. 6.18), no friction model", ""]
    lines.append(f"Scaled condition number of the regressor: {condition:.3g}.")
    lines.append(f"Negative masses or inertias in the OLS estimate: {', '.join(negative) or 'none'}.")
    lines.append("")
    lines.append(ols.report(inertial).replace("# Identification", "### OLS estimate"))

    # -- the toolkit's way -----------------------------------------------------------------
    trajectory = gid.excitation.optimize(machine, friction=FRICTION, starts=args.starts, seed=args.seed)
    t = np.arange(0.0, 4 * trajectory.period, 2e-3)
    data = gid.simulate(machine, *trajectory.task(t), inertial, friction, 0.01, args.seed + 2, t)
    base = gid.structural_base(machine, FRICTION)
    physical = gid.identify(machine, data, method="physical", friction=FRICTION, base=base, regularization=1e-4)
    wls = gid.identify(machine, data, method="wls", friction=FRICTION, base=base)
    held_out_t = np.arange(0.0, 10.0, 2e-3)
    other = gt.multisine(held_out_t, centre, (0.3, 0.12, 0.1))
    held_out = gid.regression(
        machine,
        gid.simulate(machine, other.x, other.xd, other.xdd, inertial, friction, 0.01, args.seed + 3, held_out_t),
        FRICTION,
    )
    lines += ["", "## 2. The toolkit's way: optimized excitation, base parameters, physical estimate", ""]
    lines.append(
        f"Optimized periodic Fourier-series excitation ({trajectory.period:g} s period, 4 periods): "
        f"scaled condition number {trajectory.condition:.3g} ({condition / trajectory.condition:.0f}x lower)."
    )
    lines.append(f"Base parameters (rank {base.rank}): " + "; ".join(base.expressions()) + ".")
    lines.append(f"No effect on the forces: {', '.join(base.no_effect)} (the 3-DOF platform turns about Y only).")
    lines.append("")
    lines.append(wls.report(truth).replace("# Identification", "### WLS estimate"))
    lines.append("### Physically consistent estimate (every pseudo-inertia PSD), against the truth")
    lines.append("")
    lines += error_table(physical, wls, truth)
    lines.append("")
    fits = ", ".join(f"{a} {v:.2f} %" for a, v in physical.fit.items())
    held = ", ".join(f"{a} {v:.2f} %" for a, v in physical.validate(held_out).items())
    lines.append(f"Fit on the estimation data: {fits}. Held-out fit (another trajectory): {held}.")
    lines.append(
        "Smallest pseudo-inertia eigenvalue per body: "
        + ", ".join(f"{b} {v:.3g}" for b, v in physical.margins.items())
        + "."
    )
    text = "\n".join(lines) + "\n"
    print(text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    temporary = args.out.with_suffix(".tmp")
    temporary.write_text(text, encoding="utf-8")
    temporary.replace(args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
