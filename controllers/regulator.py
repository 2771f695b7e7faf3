"""Robust output regulator for quadrotor attitude (seed 000, eq. 4.64–4.67).

One job: design (pole placement) and run the observer-based error-feedback
regulator with an internal model of the exosystem frequencies,
``ζ1' = (A + BK − G1 C) ζ1 + G1 e``, ``ζ2' = −G2 C ζ1 + Φ ζ2 + G2 e``,
``u = K ζ1 − Γ ζ2``, for the attitude linearized about hover (state = quaternion
vector part and body rates, input = the three torque inputs u2…u4 [N], torque
= d·u). Includes the seed's simulation scenarios: a local rigid-body attitude
and altitude model (PD + gravity compensation for altitude) with sinusoidal
disturbance torques, integrated by RK4, either stabilizing the identity attitude
or tracking the coning reference of §4.4.1.2 (eq. 4.69):
``Q_r = [cos(φr/2), cos(ω t) sin(φr/2), sin(ω t) sin(φr/2), 0]`` — the body z
axis precesses about the vertical on a cone of half-angle φr. The regulated
error is the vector part of ``Q_r* ⊗ Q`` (eq. 4.40 to first order).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from scipy.signal import place_poles

from controllers.integrate import rk4_step
from controllers.lti import ZohLTI


@dataclass(frozen=True)
class AttitudeModel:
    """Rigid body: mass [kg], arm d [m], principal inertias [kg·m²], gravity [m/s²]."""

    mass: float
    arm: float
    inertia: tuple[float, float, float]
    g: float = 9.81

    def linear(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(A, B, C) about hover: q_v' = ω/2, ω' = (d/I) u, y = q_v."""
        a = np.zeros((6, 6))
        a[:3, 3:] = 0.5 * np.eye(3)
        b = np.zeros((6, 3))
        b[3:, :] = np.diag(self.arm / np.asarray(self.inertia))
        c = np.hstack([np.eye(3), np.zeros((3, 3))])
        return a, b, c


@dataclass(frozen=True)
class RegulatorGains:
    """K (3×6), G1 (6×3), G2 (6×3), Φ (6×6), Γ (3×6), and the internal-model frequencies [rad/s]."""

    K: np.ndarray
    G1: np.ndarray
    G2: np.ndarray
    Phi: np.ndarray
    Gamma: np.ndarray
    frequencies: tuple[float, float, float]


def internal_model(frequencies: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Φ = diag([[0, 1], [−ω_i², 0]]) and Γ selecting the first state of each block (eq. 4.65–4.66)."""
    phi = np.zeros((6, 6))
    gamma = np.zeros((3, 6))
    for i, w in enumerate(frequencies):
        phi[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = [[0.0, 1.0], [-(w**2), 0.0]]
        gamma[i, 2 * i] = 1.0
    return phi, gamma


def design_regulator(model: AttitudeModel, *, frequencies: tuple[float, float, float],
                     k_poles: list[float], observer_poles: list[float]) -> RegulatorGains:
    """Pole placement: A + BK has ``k_poles``; the observer of [x; ξ] has ``observer_poles``.

    The observer estimates the plant state and an input disturbance ``Γ ξ`` with
    ξ' = Φ ξ; its error matrix is ``[[A, BΓ], [0, Φ]] − [G1; G2] [C 0]``.
    """
    a, b, c = model.linear()
    phi, gamma = internal_model(frequencies)
    k = -place_poles(a, b, k_poles).gain_matrix
    a_aug = np.block([[a, b @ gamma], [np.zeros((6, 6)), phi]])
    c_aug = np.hstack([c, np.zeros((3, 6))])
    with warnings.catch_warnings():  # repeated poles: the robust KNV iteration may not "converge"
        warnings.simplefilter("ignore", UserWarning)
        g = place_poles(a_aug.T, c_aug.T, observer_poles).gain_matrix.T
    achieved = np.sort_complex(np.linalg.eigvals(a_aug - g @ c_aug))
    if not np.allclose(achieved, np.sort_complex(np.asarray(observer_poles, dtype=complex)), atol=1e-6 * 10):
        raise ValueError(f"observer pole placement failed: got {np.round(achieved, 4).tolist()}")
    return RegulatorGains(k, g[:6], g[6:], phi, gamma, tuple(frequencies))


class OutputRegulator:
    """Runtime block: ``step(e, dt) -> u`` with e = attitude error output (3,), u = torque inputs [N]."""

    def __init__(self, model: AttitudeModel, gains: RegulatorGains) -> None:
        a, b, c = model.linear()
        ac = np.block([[a + b @ gains.K - gains.G1 @ c, np.zeros((6, 6))], [-gains.G2 @ c, gains.Phi]])
        bc = np.vstack([gains.G1, gains.G2])
        cc = np.hstack([gains.K, -gains.Gamma])
        self.gains = gains
        self._lti = ZohLTI(ac, bc, cc)

    def reset(self) -> None:
        """Zero the observer and internal-model states."""
        self._lti.reset()

    def step(self, measurement: np.ndarray, dt: float) -> np.ndarray:
        """Command u(t) [N] for error output e(t); then advance the controller by dt [s]."""
        return self._lti.step(measurement, dt)

    def state(self) -> dict[str, list[float]]:
        """ζ1 (plant-error observer) and ζ2 (internal model) as plain lists."""
        return {"zeta1": self._lti.x[:6].tolist(), "zeta2": self._lti.x[6:].tolist()}


def quat_multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product, scalar first."""
    p0, pv, q0, qv = p[0], p[1:], q[0], q[1:]
    return np.concatenate([[p0 * q0 - pv @ qv], p0 * qv + q0 * pv + np.cross(pv, qv)])


@dataclass(frozen=True)
class Disturbance:
    """Torques A_i = amplitude_i sin(ω t + phase_i) [N·m]."""

    amplitude: tuple[float, float, float]
    phase: tuple[float, float, float]
    omega: float

    def __call__(self, t: float) -> np.ndarray:
        return np.asarray(self.amplitude) * np.sin(self.omega * t + np.asarray(self.phase))


@dataclass(frozen=True)
class ConingReference:
    """Coning attitude reference (4.69): tilt ``phi_r`` [rad] about a horizontal axis turning at ``omega`` [rad/s]."""

    phi_r: float
    omega: float

    def __call__(self, t: float) -> np.ndarray:
        """Q_r(t), scalar first."""
        s = np.sin(self.phi_r / 2)
        return np.array([np.cos(self.phi_r / 2), np.cos(self.omega * t) * s, np.sin(self.omega * t) * s, 0.0])


def attitude_error(q: np.ndarray, q_ref: np.ndarray | None = None) -> np.ndarray:
    """Vector part of ``Q_r* ⊗ Q`` (Q itself without reference), sign chosen so the scalar part is ≥ 0."""
    qe = q if q_ref is None else quat_multiply(q_ref * np.array([1.0, -1.0, -1.0, -1.0]), q)
    return qe[1:] * (1.0 if qe[0] >= 0 else -1.0)


@dataclass(frozen=True)
class RegulatorRun:
    """Simulation output: t [s], quaternion (N,4), body rates (N,3), z [m], inputs u1…u4 (N,4), error e (N,3)."""

    t: np.ndarray
    q: np.ndarray
    omega: np.ndarray
    z: np.ndarray
    u: np.ndarray
    error: np.ndarray

    def attitude_error(self) -> np.ndarray:
        """‖e‖ per sample (≈ half the attitude-error angle [rad])."""
        return np.linalg.norm(self.error, axis=1)


def simulate_regulator(model: AttitudeModel, regulator: OutputRegulator, *, q0: np.ndarray, z0: float, z_ref: float,
                       disturbance: Disturbance, t_end: float, dt: float = 0.005,
                       kp_z: float | None = None, kv_z: float | None = None,
                       reference: ConingReference | None = None) -> RegulatorRun:
    """Seed 000 §4.4 scenario on the local nonlinear model (RK4, step dt [s]): stabilization, or tracking ``reference``.

    Attitude: ``Q' = ½ Q ⊗ [0, ω]``, ``J ω' = −ω × Jω + d u + A(t)``. Altitude (z
    down): ``w' = −(u1/m) R33 + g``, ``u1 = (m g + Kp (z − z_r) + Kv w)/R33``. Kp,
    Kv are not given by the seed; default m·(2 rad/s)² and 2·m·2 rad/s (critically damped).
    """
    inertia = np.asarray(model.inertia)
    kp_z = model.mass * 4.0 if kp_z is None else kp_z
    kv_z = model.mass * 4.0 if kv_z is None else kv_z
    regulator.reset()
    x = np.concatenate([np.asarray(q0, dtype=float) / np.linalg.norm(q0), np.zeros(3), [z0, 0.0]])
    steps = int(round(t_end / dt))
    out_t = np.arange(steps + 1) * dt
    qs, ws, zs, us = np.zeros((steps + 1, 4)), np.zeros((steps + 1, 3)), np.zeros(steps + 1), np.zeros((steps + 1, 4))
    es = np.zeros((steps + 1, 3))

    for i in range(steps + 1):
        q, w = x[:4], x[4:7]
        e = attitude_error(q, None if reference is None else reference(out_t[i]))
        u_att = regulator.step(e, dt).copy()
        r33 = q[0] ** 2 - q[1] ** 2 - q[2] ** 2 + q[3] ** 2
        u1 = (model.mass * model.g + kp_z * (x[7] - z_ref) + kv_z * x[8]) / r33
        qs[i], ws[i], zs[i], us[i], es[i] = q, w, x[7], np.concatenate([[u1], u_att]), e
        t0 = out_t[i]

        def f(t: float, s: np.ndarray, u_att: np.ndarray = u_att, u1: float = u1) -> np.ndarray:
            qq, ww = s[:4], s[4:7]
            dq = 0.5 * quat_multiply(qq, np.concatenate([[0.0], ww]))
            dw = (-np.cross(ww, inertia * ww) + model.arm * u_att + disturbance(t)) / inertia
            r = qq[0] ** 2 - qq[1] ** 2 - qq[2] ** 2 + qq[3] ** 2
            return np.concatenate([dq, dw, [s[8], -(u1 / model.mass) * r + model.g]])

        x = rk4_step(f, t0, x, dt)
        x[:4] /= np.linalg.norm(x[:4])
    return RegulatorRun(out_t, qs, ws, zs, us, es)


def regulator_plot(run: RegulatorRun, path: str) -> None:
    """Plot quaternion, altitude and inputs of a run to ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, 1, sharex=True, figsize=(7, 9))
    axes[0].plot(run.t, run.q)
    axes[0].set_ylabel("Q")
    axes[1].semilogy(run.t, np.maximum(run.attitude_error(), 1e-12))
    axes[1].set_ylabel("‖e‖")
    axes[2].plot(run.t, run.z)
    axes[2].set_ylabel("z [m]")
    axes[3].plot(run.t, run.u[:, 1:])
    axes[3].set_ylabel("u2…u4 [N]")
    axes[3].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
