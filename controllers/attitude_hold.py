"""Attitude hold on the gimbal bench (seed 002 §5.4.4): three PIDs on the Euler angles and a torque mixer.

``AttitudeHold`` is the runtime block: one ``controllers.pid.PID`` per axis
(roll φ, pitch θ, yaw ψ, ZYX Euler angles [rad]) whose derivative is the Euler
rate from the gyro through the seed's Euler-rate map
(``controllers.attitude.euler_rates``), output a body torque demand [N·m]
limited to the mixer's per-axis authority (anti-windup by the PID's
back-calculation); ``TorqueMixer`` turns that demand into ESC pulse widths [µs]
and, for tilting layouts, servo tilt references [rad].

Mixer derivation (from ``plants.allocation``, not from the seed's printed
matrices). Rotor i at ``l_i`` pushes ``f_i n_i`` with ``n_i = R_y(β_i)(−e_z) =
cos β_i (−e_z) + sin β_i (−e_x)``, and its body torque per newton,
``rotor_torque(l_i, n_i, spin_i, c)``, is linear in ``n_i``. So with the thrust
components ``v_i = f_i cos β_i`` (along −z) and ``h_i = f_i sin β_i`` (along −x)
the torque is exactly linear, ``τ = Σ t_z,i v_i + t_x,i h_i`` with
``t_z,i = rotor_torque(l_i, −e_z, …)`` and ``t_x,i = rotor_torque(l_i, −e_x, …)``:
solve for ``(v, h)``, then ``f_i = |(v_i, h_i)|``, ``β_i = atan2(h_i, v_i)``. No
small-angle approximation; fixed layouts only have the ``v`` columns.

* X quad (rotors 1, 3 CCW): ``t_z,i = (−l_y,i, l_x,i, spin_i c)``, i.e. seed 002's
  ``τ_φ = d sinϕ (−f1 + f2 + f3 − f4)``, ``τ_θ = d cosϕ (f1 + f2 − f3 − f4)``,
  ``τ_ψ = c (f1 − f2 + f3 − f4)`` (2.41); rank 3, the common thrust is free.
* ``tilt_birotor_y`` (rotor 1 at (d, 0, 0) CCW, rotor 2 at (−d, 0, 0) CW):
  ``t_z,1 = (0, d, c)``, ``t_z,2 = (0, −d, −c)``, ``t_x,1 = (c, 0, 0)``,
  ``t_x,2 = (−c, 0, 0)``, hence ``τ_φ = c (h1 − h2)``, ``τ_θ = d (v1 − v2)``,
  ``τ_ψ = c (v1 − v2) = (c/d) τ_θ``. Pitch is differential thrust (seed 002 ch. 5:
  ``θ'' = d U_Δ cos β / I_yy`` ✓), roll is differential tilt acting only through
  the rotors' drag reaction (c = k_m/k_f), common tilt gives no torque about the
  pivot (only a force along x), and yaw cannot be commanded independently of
  pitch.
* ``tilt_birotor_lateral`` (rotor 1 at (0, d, −h) CCW, rotor 2 at (0, −d, −h) CW):
  ``t_z,1 = (−d, 0, c)``, ``t_z,2 = (d, 0, −c)``, ``t_x,1 = (c, h, −d)``,
  ``t_x,2 = (−c, h, d)``, hence ``τ_φ = d (v2 − v1) + c (h1 − h2)``,
  ``τ_θ = h (h1 + h2)``, ``τ_ψ = c (v1 − v2) + d (h2 − h1)``: roll by differential
  thrust, pitch by common tilt, yaw by differential tilt — rank 3 with h > 0.

Controlled axes: roll, pitch, yaw in that priority, each kept if its torque
row raises the rank of the rows already kept; the others get no torque demand.
Solution: the weighted minimum-norm ``Δ = S (B S)⁺ τ`` with ``S`` each
actuator's range around the base (thrust: ``min(f0, f_max − f0)`` [N]; tilt:
``f0 sin β_max`` [N]), so each actuator takes a share in proportion to its
range. Saturation: ``v ≥ 0``, ``|β| ≤`` the servo limit, ``f ≤ f_max``;
the ESC command follows from the inverse ESC map of ``plants.actuators``.

``controllers.attitude_design.design_axis`` derives one axis's gains (seed 002 ch. 4) from its inertia,
actuator and loop delay; the rig files' ``[experiment.hold]`` gains come from it.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Sequence

import numpy as np

from controllers.attitude import euler_rate_values, wrap_angle
from controllers.pid import PID
from plants import allocation
from plants.actuators import EscParams, ServoParams, esc_command_for_speed, esc_speed_target
from plants.allocation import FrameParams

AXES = ("roll", "pitch", "yaw")


def _floats(v: Sequence[float] | np.ndarray) -> list[float]:
    """``v`` as a list of floats: a list as it is (the control cycle passes lists), an array converted."""
    return v if type(v) is list else np.asarray(v, dtype=float).tolist()


def _controllable(rows: np.ndarray) -> list[int]:
    """Indices of the rows kept in order: each one that raises the rank of those before it."""
    tol = 1e-9 * float(np.abs(rows).max())
    kept: list[int] = []
    for k in range(len(rows)):
        if np.linalg.matrix_rank(rows[kept + [k]], tol=tol) == len(kept) + 1:
            kept.append(k)
    return kept


class TorqueMixer:
    """Body torque demand [N·m] (roll, pitch, yaw) → ESC pulse widths [µs] and tilt references [rad].

    ``throttle_us`` is the base ESC command; its steady rotor speed sets the base
    thrust ``f0`` [N] each rotor mixes around. ``esc.command`` must be ``"us"``;
    ``servo`` is used by tilting layouts only. After construction: ``names``
    (command channels), ``axes`` (controlled axes), ``authority_nm`` (per axis,
    the largest torque that alone keeps every actuator in range; 0 if
    uncontrolled), ``base_speed_rad_s``, ``base_thrust_n``. See the module docstring.
    """

    def __init__(self, frame: FrameParams, esc: EscParams, servo: ServoParams, throttle_us: float) -> None:
        if esc.command != "us":
            raise ValueError("the mixer writes ESC pulse widths: esc.command must be 'us'")
        geo = allocation.geometry(frame)
        n, c = geo.n, frame.k_m / frame.k_f
        self.k_f, self.esc, self.tilting, self.rotors = frame.k_f, esc, geo.tilting, n
        self.base_speed_rad_s = float(esc_speed_target(np.array([throttle_us]), esc)[0])
        self.base_thrust_n = frame.k_f * self.base_speed_rad_s**2
        self.max_thrust_n = frame.k_f * esc.speed_max_rad_s**2
        if not 0.0 < self.base_thrust_n < self.max_thrust_n:
            raise ValueError(f"throttle_us {throttle_us:g} must lie strictly inside the ESC's working range")
        self.tilt_limit_rad = servo.limit_rad
        self.names = [f"motor{i + 1}" for i in range(n)] + ([f"tilt{i + 1}" for i in range(n)] if geo.tilting else [])
        along = [np.array([0.0, 0.0, -1.0])] + ([np.array([-1.0, 0.0, 0.0])] if geo.tilting else [])
        matrix = np.hstack([
            allocation.wrench_from_directions(geo.positions, geo.spins, c, np.repeat(d[:, None], n, axis=1))[3:]
            for d in along
        ])  # (3, n) or (3, 2n): torque [N·m] per newton of v (then h)
        ranges = [min(self.base_thrust_n, self.max_thrust_n - self.base_thrust_n)] * n
        if geo.tilting:
            ranges += [self.base_thrust_n * math.sin(self.tilt_limit_rad)] * n
        scale = np.array(ranges)
        self.axes = [AXES[k] for k in _controllable(matrix * scale)]
        self._kept = kept = [AXES.index(a) for a in self.axes]
        self._gain = scale[:, None] * np.linalg.pinv((matrix * scale)[kept])  # (m, len(kept)) [N per N·m]
        self._gain_rows = self._gain.tolist()
        self.authority_nm = np.zeros(3)
        self.authority_nm[kept] = 1.0 / np.max(np.abs(self._gain) / scale[:, None], axis=0)

    def mix(self, torque_nm: Sequence[float]) -> dict[str, float]:
        """Commands by channel name: ``motorI`` [µs], ``tiltI`` [rad], saturated at ESC range and servo travel.

        Scalar math on the rotor path (it runs every control cycle); NumPy for the tilting layouts.
        """
        torque = _floats(torque_nm)
        demand = [torque[k] for k in self._kept]
        comp = [sum(map(operator.mul, row, demand)) for row in self._gain_rows]
        base, limit, esc = self.base_thrust_n, self.max_thrust_n, self.esc
        for i in range(self.rotors):
            comp[i] += base
        if not self.tilting:
            return {name: esc_command_for_speed(math.sqrt(min(max(c, 0.0), limit) / self.k_f), esc)
                    for name, c in zip(self.names, comp)}
        v, h = np.split(np.array(comp), 2)
        v = np.maximum(v, 0.0)
        beta = np.clip(np.arctan2(h, v), -self.tilt_limit_rad, self.tilt_limit_rad)
        speed = np.sqrt(np.minimum(np.hypot(v, h), limit) / self.k_f)
        values = np.concatenate([esc_command_for_speed(speed, esc), beta])
        return dict(zip(self.names, values.tolist()))


class AttitudeHold:
    """PID attitude hold: ``step(attitude, gyro, reference, dt) -> commands`` (see module docstring).

    Gains per axis (roll, pitch, yaw): ``kp`` [N·m/rad], ``ki`` [N·m/(rad·s)],
    ``kd`` [N·m·s/rad]. Axes the mixer cannot control keep their PID disabled
    (zero torque). ``torque_nm`` holds the latest demand; ``torque_offset_nm`` [N·m] is added to it
    before the mixer (an injected excitation, ``rig run sweep``; zero otherwise).
    """

    def __init__(self, mixer: TorqueMixer, *, kp: Sequence[float], ki: Sequence[float], kd: Sequence[float]) -> None:
        self.mixer = mixer
        limits = [a if a > 0 else math.inf for a in mixer.authority_nm]
        self.pids = [PID(kp=p, ki=i, kd=d, u_min=-a, u_max=a) for p, i, d, a in zip(kp, ki, kd, limits)]
        for axis, pid in zip(AXES, self.pids):
            pid.enable(axis in mixer.axes, manual=0.0)
        self.torque_nm = np.zeros(3)
        self.torque_offset_nm = np.zeros(3)

    def reset(self) -> None:
        """Clear the integrators and the torque demand."""
        for pid in self.pids:
            pid.reset()
        self.torque_nm[:] = 0.0

    def step(self, attitude_rad: Sequence[float], gyro_rad_s: Sequence[float], reference_rad: Sequence[float], dt: float) -> dict[str, float]:
        """Commands for one cycle.

        ``attitude_rad`` (φ, θ, ψ) and ``reference_rad`` are ZYX Euler angles [rad],
        ``gyro_rad_s`` the body rates [rad/s], ``dt`` [s] the time since the previous step.
        The error is wrapped to [−π, π), so a yaw near ±π takes the short way.
        """
        phi, theta, _ = attitude = _floats(attitude_rad)
        rates = euler_rate_values(phi, theta, *_floats(gyro_rad_s))
        reference = _floats(reference_rad)
        offset = self.torque_offset_nm.tolist()
        torque = [0.0, 0.0, 0.0]
        for k, pid in enumerate(self.pids):
            measured = reference[k] - wrap_angle(reference[k] - attitude[k])
            torque[k] = pid.step(measured, dt, setpoint=reference[k], rate=rates[k])
        self.torque_nm[:] = torque
        return self.mixer.mix([t + o for t, o in zip(torque, offset)])

    def state(self) -> dict[str, object]:
        """Torque demand [N·m] and each axis's PID state."""
        return {"torque_nm": self.torque_nm.tolist(), **{a: pid.state() for a, pid in zip(AXES, self.pids)}}
