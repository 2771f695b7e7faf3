"""Attitude estimators on simulated IMU data with known truth (seed 002 §5.4.3, Table 5.5)."""

import numpy as np
import pytest

from controllers.attitude import euler_rates, euler_to_matrix, matrix_to_euler
from controllers.estimators import ComplementaryFilter, DCMFilter, VectorKalmanFilter, compare_estimates


def _imu(seed=1, n=3000, dt=0.02):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    ang = np.column_stack([0.2 * np.sin(0.5 * t), 0.15 * np.sin(0.3 * t + 1), 0.5 * np.sin(0.1 * t)])
    rot = [euler_to_matrix(*a) for a in ang]
    w = np.zeros((n, 3))
    for i in range(n - 1):  # body rate from R' = R [ω]×
        m = rot[i].T @ rot[i + 1]
        skew = (m - m.T) / (2 * dt)
        w[i] = [skew[2, 1], skew[0, 2], skew[1, 0]]
    w[-1] = w[-2]
    gyro = w + np.array([0.02, -0.015, 0.01]) + rng.normal(0, 0.01, (n, 3))  # bias + noise
    accel = np.array([-(r.T @ [0, 0, 9.81]) for r in rot]) + rng.normal(0, 1.5, (n, 3))  # vibration noise
    mag = np.array([r.T @ [0.4, 0.0, 0.3] for r in rot]) + rng.normal(0, 0.03, (n, 3))
    return ang, gyro, accel, mag, dt


def _run(f, gyro, accel, mag, dt):
    return np.array([f.step((g, a, m), dt).copy() for g, a, m in zip(gyro, accel, mag)])


def test_euler_round_trip_and_rate_map():
    r = euler_to_matrix(0.3, -0.2, 1.0)
    assert matrix_to_euler(r) == pytest.approx([0.3, -0.2, 1.0])
    assert euler_rates(0.0, 0.0, np.array([0.1, 0.2, 0.3])) == pytest.approx([0.1, 0.2, 0.3])


def test_kalman_error_variance_below_complementary():
    ang, gyro, accel, mag, dt = _imu()
    est = {
        # α = T/(T + dt) = 0.96 at 50 Hz; NB with T ≥ 1 s the complementary filter catches up on this data
        "complementary": _run(ComplementaryFilter(time_constant=0.5), gyro, accel, mag, dt),
        "kalman": _run(VectorKalmanFilter(gyro_noise=0.01, gyro_bias=0.03, mag_noise=0.03, accel_noise=1.5),
                       gyro, accel, mag, dt),
        "dcm": _run(DCMFilter(), gyro, accel, mag, dt),
    }
    score = compare_estimates(ang, est, skip=250)
    assert np.all(score["kalman"].variance < score["complementary"].variance)
    assert np.all(score["dcm"].rms < 0.05)  # PI drift correction removes the gyro bias


def test_dcm_takes_no_gravity_direction_from_a_zero_accelerometer_and_keeps_its_estimate():
    """A sample with no specific force (free fall, an accelerometer reading zero) corrects nothing of roll and pitch,
    as the Razor firmware's AHRS weighs its gravity term to zero there. It raised ZeroDivisionError, which stopped a
    run, and in the Razor's emulator (the same filter) even an encoder-attitude hold."""
    level, still, mag = np.array([0.0, 0.0, -9.81]), np.zeros(3), np.array([0.4, 0.0, 0.3])
    tilted = np.array([-(euler_to_matrix(0.2, -0.1, 0.0).T @ [0, 0, 9.81])])[0]
    dcm = DCMFilter(kp=1.0, ki=0.0)
    assert np.isnan(dcm.step((still, still, mag), 0.01)).all()  # no estimate before a gravity direction
    assert dcm.step((still, tilted, mag), 0.01)[:2] == pytest.approx([0.2, -0.1])  # it starts on the first one
    for _ in range(200):  # 2 s of zero specific force at rest: the tilt stays where it was
        held = dcm.step((still, still, mag), 0.01)
    assert held[:2] == pytest.approx([0.2, -0.1], abs=1e-12)
    for _ in range(1000):  # gravity back, level: the correction pulls the tilt in again
        back = dcm.step((still, level, mag), 0.01)
    assert np.abs(back[:2]).max() < 0.01
    assert np.isnan(DCMFilter().step((still, np.full(3, np.nan), mag), 0.01)).all()  # a NaN reading stays NaN
