"""filterpy's EKF and UKF on the prismatic robot (models/prismatic_robot.toml), one sample
(10 ms: predict with one RK4 step of f, then update with y = (x1, x2)), timed per
predict + update: the yardstick for `cargo bench --bench observers` (predict_update/ekf, /ukf).

    pip install numpy filterpy && python3 benches/peers/filterpy_robot.py
"""
import time

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter, MerweScaledSigmaPoints, UnscentedKalmanFilter

a, b, dt = 1.0, 3.0, 0.01
u = np.zeros(2)


def f(x):
    x1, x2, x3, x4 = x
    m = a * x2**2 + b
    return np.array([x3 / m, x4 / a, u[0], -2 * a * x2 * x3**2 / m**2 + u[1]])


def jac(x):
    x1, x2, x3, x4 = x
    m = a * x2**2 + b
    return np.array([
        [0, -x3 * 2 * a * x2 / m**2, 1 / m, 0],
        [0, 0, 0, 1 / a],
        [0, 0, 0, 0],
        [0, -2 * a * x3**2 * (m**2 - x2 * 2 * m * 2 * a * x2) / m**4, -4 * a * x2 * x3 / m**2, 0],
    ])


def rk4(x, h=dt):
    k1 = f(x)
    k2 = f(x + h / 2 * k1)
    k3 = f(x + h / 2 * k2)
    k4 = f(x + h * k3)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


H = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]])
Q = np.diag([1e-8, 1e-8, 1e-6, 1e-6]) * dt
R = np.eye(2) * 1e-4


class RobotEKF(ExtendedKalmanFilter):
    def predict_x(self, u=0):
        self.x = rk4(self.x)


def time_it(step, n=3000, repeats=5):
    """Mean time per step over `n` steps, `repeats` times: (min, median) in microseconds.
    The minimum is what `timeit` reports (the others are the same work slowed by the
    machine); the median shows the spread."""
    for k in range(200):
        step(k)
    means = []
    for r in range(repeats):
        t0 = time.perf_counter()
        for k in range(n):
            step(200 + r * n + k)
        means.append((time.perf_counter() - t0) / n * 1e6)
    means.sort()
    return means[0], means[len(means) // 2]


ekf = RobotEKF(dim_x=4, dim_z=2)
ekf.x = np.array([0.0, 0.0, 1.0, -1.0])
ekf.P = np.eye(4)
ekf.Q, ekf.R = Q, R


def ekf_step(k):
    t = k * dt
    u[:] = [np.sin(0.7 * t), np.cos(0.3 * t)]
    ekf.F = np.eye(4) + jac(ekf.x) * dt
    ekf.predict()
    z = np.array([0.1 * np.sin(0.5 * t), 0.3 + 0.05 * np.cos(0.2 * t)])
    ekf.update(z, HJacobian=lambda x: H, Hx=lambda x: H @ x)


points = MerweScaledSigmaPoints(4, alpha=1.0, beta=2.0, kappa=0.0)
ukf = UnscentedKalmanFilter(dim_x=4, dim_z=2, dt=dt, hx=lambda x: x[:2], fx=lambda x, dt: rk4(x, dt), points=points)
ukf.x = np.array([0.0, 0.0, 1.0, -1.0])
ukf.P = np.eye(4)
ukf.Q, ukf.R = Q, R


def ukf_step(k):
    t = k * dt
    u[:] = [np.sin(0.7 * t), np.cos(0.3 * t)]
    ukf.predict()
    z = np.array([0.1 * np.sin(0.5 * t), 0.3 + 0.05 * np.cos(0.2 * t)])
    ukf.update(z)


for name, step in [("ExtendedKalmanFilter", ekf_step), ("UnscentedKalmanFilter", ukf_step)]:
    best, median = time_it(step)
    print(f"filterpy {name} predict+update: {best:.1f} us (min of 5 x 3000), median {median:.1f} us")
