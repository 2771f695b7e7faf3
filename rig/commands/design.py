"""``rig design``: offline design tools that recompute the seeds' controller numbers.

Sub-commands: ``right-inverse`` (Brunovsky F_B, G_B and a planned landing, seed
003), ``sigma`` (σ-stability of a delayed PD loop, seed 002 ch. 4) and
``regulator`` (robust output regulator gains and simulated run, seed 000:
``--case stabilize`` holds the identity attitude, ``--case tracking`` follows
the coning reference φr = 0.3142 rad precessing at ``--reference-omega``).
Each prints text or ``--json`` and can draw ``--plot PATH.png``. Options are
validated like rig files (``rig.schema``: finite, within the bounds below), so a
bad value stops with one line naming the option.
"""

from __future__ import annotations

import argparse
import warnings
from dataclasses import dataclass, field

import numpy as np

from rig import outputs
from rig.commands import SUMMARIES
from rig.commands._common import add_overwrite_argument, check_steps, load_options, print_json
from rig.errors import ConfigError, RigError


@dataclass(frozen=True)
class RightInverseOptions:
    """``rig design right-inverse``: transfer function, and a landing θ0 → θ1 at ``tf`` re-planned every ``t1``."""

    num: list[float] = field(metadata={"nonempty": True, "doc": "numerator, descending powers of s"})
    den: list[float] = field(metadata={"nonempty": True, "doc": "denominator, descending powers of s"})
    theta0: float = field(default=0.0, metadata={"doc": "initial output [rad]"})
    theta1: float | None = field(default=None, metadata={"doc": "final output [rad]"})
    tf: float | None = field(default=None, metadata={"gt": 0.0, "doc": "landing time [s]"})
    t1: float | None = field(default=None, metadata={"gt": 0.0, "doc": "re-planning interval [s]"})


@dataclass(frozen=True)
class SigmaOptions:
    """``rig design sigma``: plant N(s)/(s² D(s)) with loop delay, and gain pairs to check."""

    num: list[float] = field(metadata={"nonempty": True, "doc": "N(s), descending powers"})
    den: list[float] = field(metadata={"nonempty": True, "doc": "D(s), descending powers"})
    delay: float = field(metadata={"min": 1e-9, "doc": "loop delay τ [s]"})
    check: list[float] | None = field(default=None, metadata={"doc": "kp, kd pairs"})

    def validate(self) -> None:
        """``--check`` takes whole (kp, kd) pairs."""
        if self.check is not None and len(self.check) % 2:
            raise ConfigError("check", f"expected KP KD pairs (an even count of numbers), got {len(self.check)}")


@dataclass(frozen=True)
class RegulatorOptions:
    """``rig design regulator``: internal-model frequency, reference, simulated span and step."""

    omega0: float | None = field(default=None, metadata={"gt": 0.0, "doc": "internal-model frequency [rad/s]"})
    reference_omega: float | None = field(default=None, metadata={"doc": "precession rate of the coning reference [rad/s]"})
    t_end: float = field(default=40.0, metadata={"gt": 0.0, "doc": "simulated time [s]"})
    dt: float = field(default=0.01, metadata={"gt": 0.0, "doc": "integration and control step [s]"})

    def validate(self) -> None:
        """The step fits in the span, and the frequencies are below the step's Nyquist rate π/dt."""
        if self.dt > self.t_end:
            raise ConfigError("dt", f"must not exceed --t-end ({self.t_end:g} s), got {self.dt:g}")
        nyquist = np.pi / self.dt
        for name in ("omega0", "reference_omega"):
            value = getattr(self, name)
            if value is not None and not abs(value) < nyquist:
                raise ConfigError(name, f"must be below π/dt = {nyquist:.4g} rad/s (the Nyquist rate of --dt), got {value:g}")


def _cplx(z: complex) -> list[float]:
    return [float(z.real), float(z.imag)]


def _right_inverse(args: argparse.Namespace) -> int:
    from controllers.right_inverse import design_from_transfer_function, landing_plot, simulate_landing

    opts = load_options(RightInverseOptions, args)
    _check_plot(args)
    if opts.theta1 is None and args.plot:
        raise RigError("--plot needs a landing spec (--theta1, --tf, --t1)")
    if opts.theta1 is None and (opts.tf is not None or opts.t1 is not None):  # as the regulator's options of a case
        raise ConfigError("--tf" if opts.tf is not None else "--t1", "needs --theta1 (the landing's target): without it no landing is planned")
    if opts.den[0] == 0:  # it was dropped without a word: the order fell by one
        raise ConfigError("--den[0]", "the leading coefficient must be non-zero")
    if opts.theta1 is not None:
        if opts.tf is None or opts.t1 is None or opts.tf <= opts.t1:
            raise RigError("--theta1 needs --tf and --t1 with tf > t1")
        dt = min(opts.t1 / 20, 0.01)
        check_steps("--tf", opts.tf, dt)
    try:
        with np.errstate(all="ignore"):  # a design past floating point is refused below, in one line
            plant = design_from_transfer_function(opts.num, opts.den)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise RigError(str(exc)) from exc
    if not all(np.all(np.isfinite(m)) for m in (plant.form.F_B, plant.form.G_B, plant.form.T_B)):
        raise RigError("the Brunovsky form of --num/--den is not finite: its coefficients are past floating point")
    out: dict = {"F_B": plant.form.F_B.tolist(), "G_B": plant.form.G_B.tolist(),
                 "T_B": plant.form.T_B.tolist(), "indices": list(plant.form.indices)}
    if opts.theta1 is not None:
        with np.errstate(all="ignore"):
            run = simulate_landing(plant, theta0=opts.theta0, theta1=opts.theta1, tf=opts.tf, t1=opts.t1, dt=dt)
        if not (np.all(np.isfinite(run.x)) and np.all(np.isfinite(run.u))):  # printed as "final state [nan nan]", exit 0
            raise RigError(f"the landing simulation left floating point (final state {run.x[-1].tolist()}): --theta0/--theta1 "
                           "or --tf/--t1 are past what it can carry")
        stride = max(1, len(run.t) // 200)
        out["landing"] = {"t_s": run.t[::stride].tolist(), "x1": run.x[::stride, 0].tolist(),
                          "u": run.u[::stride, 0].tolist(), "final_state": run.x[-1].tolist(),
                          "max_abs_u": float(np.abs(run.u).max())}
        if args.plot:
            _write_plot(args, lambda p: landing_plot(run, p))
    if args.json:
        print_json(out, one_line=True)
    else:
        print(f"controllability indices: {out['indices']}")
        print(f"F_B = {np.array2string(plant.form.F_B, precision=4)}")
        print(f"G_B = {np.array2string(plant.form.G_B, precision=4)}")
        if "landing" in out:
            print(f"landing: final state {np.round(out['landing']['final_state'], 6)}, max |u| {out['landing']['max_abs_u']:.4g}")
    return 0


def _sigma(args: argparse.Namespace) -> int:
    from controllers.sigma_stability import DelayedPDPlant, check_gains, sigma_design, sigma_plot

    opts = load_options(SigmaOptions, args)
    _check_plot(args)
    try:
        plant = DelayedPDPlant(tuple(opts.num), tuple(opts.den), opts.delay)
    except ValueError as exc:
        raise RigError(str(exc)) from exc
    try:
        with np.errstate(all="ignore"), warnings.catch_warnings():  # a plant past floating point fails here, in one line
            warnings.simplefilter("ignore", RuntimeWarning)
            design = sigma_design(plant)
    except ValueError as exc:  # SciPy's own words ("linprog: A_ub must not contain inf") name no option: ours do
        raise RigError(f"--num/--den/--delay: no σ design for this plant ({exc})") from exc
    g = design.gains_sigma_max
    out = {
        "sigma_max": design.sigma_max,
        "kp": g.kp,
        "kd": g.kd,
        "rightmost_root": _cplx(g.rightmost_root),
        "closed_form": None if design.closed_form is None else {
            "sigma_max": design.closed_form.sigma_max, "kp": design.closed_form.kp, "kd": design.closed_form.kd},
        "chebyshev": [{"sigma": s, "kp": c.kp, "kd": c.kd, "depth": design.chebyshev_depth[s],
                       "rightmost_root": _cplx(c.rightmost_root)} for s, c in design.chebyshev.items()],
    }
    if opts.check:
        pairs = np.asarray(opts.check, dtype=float).reshape(-1, 2)
        try:
            with np.errstate(all="ignore"):  # gains out of float's reach are refused in one line below, not warned about
                out["checks"] = [{"kp": c.kp, "kd": c.kd, "rightmost_root": _cplx(c.rightmost_root)}
                                 for c in (check_gains(plant, *k) for k in pairs)]
        except ValueError as exc:  # gains so large the root search cannot be run (controllers.quasipolynomial)
            raise ConfigError("--check", str(exc)) from None
    if args.plot:
        _write_plot(args, lambda p: sigma_plot(design, p))
    if args.json:
        print_json(out, one_line=True)
    else:
        print(f"sigma_max = {design.sigma_max:.6g} 1/s at kp = {g.kp:.6g}, kd = {g.kd:.6g} "
              f"(rightmost root {g.rightmost_root:.6g})")
        for c in out["chebyshev"]:
            print(f"Chebyshev centre σ = {c['sigma']:.4g}: kp = {c['kp']:.5g}, kd = {c['kd']:.5g}, "
                  f"depth {c['depth']:.4g}, rightmost Re = {c['rightmost_root'][0]:.5g}")
        for c in out.get("checks", []):
            print(f"check kp = {c['kp']}, kd = {c['kd']}: rightmost root Re = {c['rightmost_root'][0]:.6g}")
    return 0


def _regulator(args: argparse.Namespace) -> int:
    from controllers.regulator import (AttitudeModel, ConingReference, Disturbance, OutputRegulator,
                                       design_regulator, regulator_plot, simulate_regulator)
    from controllers.seeds import load

    opts = load_options(RegulatorOptions, args)
    _check_plot(args)
    check_steps("--t-end", opts.t_end, opts.dt)
    seed = load("seed000")
    quad, reg, sc = seed["quadrotor"], seed["regulator"], seed["scenario"]
    model = AttitudeModel(quad["mass_kg"], quad["arm_m"], tuple(quad["inertia_kg_m2"]), quad["g"])
    w0 = opts.omega0 if opts.omega0 is not None else reg["omega0"]
    if opts.omega0 is None and not w0 < np.pi / opts.dt:  # the default too (an explicit --omega0 is checked at load)
        raise ConfigError("--dt", f"the default --omega0 {w0:.4g} rad/s must be below π/dt = {np.pi / opts.dt:.4g} rad/s "
                                f"(the Nyquist rate of --dt), got --dt {opts.dt:g}")
    freqs = (w0, w0, w0) if args.internal_model == "disturbance" else (w0, w0, 2 * w0)
    if opts.reference_omega is not None and args.case != "tracking":
        raise RigError("--reference-omega needs --case tracking")
    try:
        gains = design_regulator(model, frequencies=freqs, k_poles=reg["K_poles"], observer_poles=reg["observer_poles"])
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise RigError(f"--omega0 {w0:g}: {exc}") from exc
    dist = Disturbance(tuple(sc["disturbance_amplitude"]), tuple(sc["disturbance_phase"]), sc["disturbance_omega"])
    ref_omega = opts.reference_omega if opts.reference_omega is not None else reg["omega0"]
    reference = ConingReference(sc["coning_phi_r"], ref_omega) if args.case == "tracking" else None
    with np.errstate(over="ignore", invalid="ignore"):  # a diverging run is refused below in one line, not warned about
        run = simulate_regulator(model, OutputRegulator(model, gains), q0=np.array(sc["q0"]), z0=sc["z0_m"],
                                 z_ref=sc["z_ref_m"], disturbance=dist, t_end=opts.t_end, dt=opts.dt, reference=reference)
    err = run.attitude_error()
    if not (np.isfinite(err).all() and np.isfinite(run.z).all()):  # it was printed as a result (final z = nan m)
        raise RigError(f"--dt {opts.dt:g}: the simulation diverged (final z = {run.z[-1]:g} m): the regulator's poles are "
                       "too fast for this step; give a smaller --dt")
    tail = run.t >= 0.75 * opts.t_end
    out = {"case": args.case, "K": gains.K.tolist(), "G1": gains.G1.tolist(), "G2": gains.G2.tolist(),
           "internal_model_rad_s": list(freqs),
           "reference": None if reference is None else {"phi_r_rad": reference.phi_r, "omega_rad_s": reference.omega},
           "final_attitude_error": float(err[-1]),
           "max_attitude_error_last_quarter": float(err[tail].max()), "final_z_m": float(run.z[-1])}
    if args.plot:
        _write_plot(args, lambda p: regulator_plot(run, p))
    if args.json:
        print_json(out, one_line=True)
    else:
        print("K =\n" + np.array2string(gains.K, precision=4))
        print(f"case {args.case}; internal model ω = {np.round(freqs, 4)} rad/s"
              + ("" if reference is None else f"; coning φr = {reference.phi_r} rad at {reference.omega:.4g} rad/s"))
        print(f"max ‖q_v‖ over the last quarter: {out['max_attitude_error_last_quarter']:.3g}; final z = {out['final_z_m']:.4f} m")
    return 0


def _check_plot(args: argparse.Namespace) -> None:
    if args.plot:
        outputs.check(args.plot, "--plot", args.overwrite, outputs.plot_suffixes())


def _write_plot(args: argparse.Namespace, draw) -> None:
    outputs.write(args.plot, "--plot", args.overwrite, lambda p: draw(str(p)), outputs.plot_suffixes())


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``rig design`` and its sub-commands."""
    parser = subparsers.add_parser("design", help=SUMMARIES["design"])
    sub = parser.add_subparsers(dest="design_command", metavar="DESIGN", required=True)

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("--json", action="store_true", help="print JSON")
        p.add_argument("--plot", metavar="PATH.png", help="write a plot")
        add_overwrite_argument(p)

    ri = sub.add_parser("right-inverse", help="Brunovsky F_B, G_B and a planned landing (seed 003)")
    ri.add_argument("--num", type=float, nargs="+", required=True, help="numerator, descending powers of s")
    ri.add_argument("--den", type=float, nargs="+", required=True, help="denominator, descending powers of s")
    ri.add_argument("--theta0", type=float, default=0.0, help="initial output [rad]")
    ri.add_argument("--theta1", type=float, help="final output [rad]")
    ri.add_argument("--tf", type=float, help="landing time [s]")
    ri.add_argument("--t1", type=float, help="re-planning interval [s]")
    common(ri)
    ri.set_defaults(func=_right_inverse)

    sg = sub.add_parser("sigma", help="σ-stability design of a delayed PD loop (seed 002 ch. 4)")
    sg.add_argument("--num", type=float, nargs="+", required=True, help="N(s) of N(s)/(s² D(s)), descending powers")
    sg.add_argument("--den", type=float, nargs="+", required=True, help="D(s), descending powers")
    sg.add_argument("--delay", type=float, required=True, help="loop delay τ [s]")
    sg.add_argument("--check", type=float, nargs="+", metavar="KP KD", help="gain pairs whose rightmost root to report")
    common(sg)
    sg.set_defaults(func=_sigma)

    rg = sub.add_parser("regulator", help="robust output regulator gains and simulated run (seed 000)")
    rg.add_argument("--omega0", type=float, help="internal-model frequency [rad/s] (default π/5)")
    rg.add_argument("--internal-model", choices=["disturbance", "coning"], default="disturbance",
                    help="(ω0, ω0, ω0) for the disturbance torques or the seed's (ω0, ω0, 2ω0)")
    rg.add_argument("--case", choices=["stabilize", "tracking"], default="stabilize",
                    help="hold the identity attitude, or track the coning reference φr = 0.3142 rad (seed 000 §4.4.1.2)")
    rg.add_argument("--reference-omega", type=float,
                    help="precession rate of the coning reference [rad/s] (default ω0; tracking only)")
    rg.add_argument("--t-end", type=float, default=40.0, help="simulated time [s]")
    rg.add_argument("--dt", type=float, default=0.01, help="integration and control step [s]")
    common(rg)
    rg.set_defaults(func=_regulator)
