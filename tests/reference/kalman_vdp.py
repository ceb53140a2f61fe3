"""Reference values for tests/kalman.rs: the continuous-discrete EKF and UKF on the Van der Pol
oscillator, computed with another tool chain (SymPy for the Jacobians, SciPy's DOP853 at
rtol 1e-12 for the prediction ODEs, NumPy for the updates in their textbook form
P+ = P - K S K^T, not gpebo's Joseph forms).

    pip install numpy scipy sympy && python3 tests/reference/kalman_vdp.py

Model: x1' = x2, x2' = mu (1 - x1^2) x2 - x1 + u, y = x1, mu = 0.8; u(t) = 0.3 sin(0.5 t)
held over each sample; measurements y_k = 2 sin(0.9 t_k) + 0.05 cos(7 t_k), t_k = 0.05 k.
x0_hat = (0.5, -0.3), P0 = diag(0.4, 0.9), Q = diag(0.01, 0.03), R = 0.02.
UKF sigma points: alpha = 1, beta = 2, kappa = 0 (Särkkä 2007, eqs. 33-34, for the prediction).
"""
import numpy as np
import sympy as sp
from scipy.integrate import solve_ivp

mu = 0.8
x1, x2, u = sp.symbols("x1 x2 u")
f = sp.Matrix([x2, mu * (1 - x1**2) * x2 - x1 + u])
A = f.jacobian([x1, x2])
f_num = sp.lambdify((x1, x2, u), f, "numpy")
A_num = sp.lambdify((x1, x2, u), A, "numpy")
H = np.array([[1.0, 0.0]])
Q = np.diag([0.01, 0.03])
R = np.array([[0.02]])
dt, N = 0.05, 200
n = 2


def u_at(t):
    return 0.3 * np.sin(0.5 * t)


def y_at(t):
    return 2 * np.sin(0.9 * t) + 0.05 * np.cos(7 * t)


def ekf_rhs(_t, s, uk):
    m, P = s[:n], s[n:].reshape(n, n)
    a = np.array(A_num(m[0], m[1], uk), dtype=float)
    dm = np.array(f_num(m[0], m[1], uk), dtype=float).ravel()
    dP = a @ P + P @ a.T + Q
    return np.concatenate([dm, dP.ravel()])


alpha, beta, kappa = 1.0, 2.0, 0.0
c = alpha**2 * (n + kappa)
lam = c - n
wm = np.full(2 * n + 1, 0.5 / c)
wc = wm.copy()
wm[0] = lam / c
wc[0] = lam / c + 1 - alpha**2 + beta


def sigma(m, P):
    L = np.linalg.cholesky(P)
    pts = [m] + [m + np.sqrt(c) * L[:, j] for j in range(n)] + [m - np.sqrt(c) * L[:, j] for j in range(n)]
    return np.array(pts)


def ukf_rhs(_t, s, uk):
    m, P = s[:n], s[n:].reshape(n, n)
    X = sigma(m, P)
    F = np.array([np.array(f_num(p[0], p[1], uk), dtype=float).ravel() for p in X])
    fbar = wm @ F
    C = sum(wc[i] * np.outer(X[i] - m, F[i] - fbar) for i in range(2 * n + 1))
    return np.concatenate([fbar, (C + C.T + Q).ravel()])


def run(rhs, update):
    m = np.array([0.5, -0.3])
    P = np.diag([0.4, 0.9])
    out = []
    for k in range(N):
        t = k * dt
        if k > 0:
            uk = u_at(t - dt)
            sol = solve_ivp(rhs, (t - dt, t), np.concatenate([m, P.ravel()]), method="DOP853",
                            rtol=1e-12, atol=1e-14, args=(uk,))
            m, P = sol.y[:n, -1], sol.y[n:, -1].reshape(n, n)
        m, P = update(m, P, y_at(t))
        out.append((m.copy(), P.copy()))
    return out


def ekf_update(m, P, y):
    S = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(S)
    return m + (K @ (np.array([y]) - H @ m)), P - K @ S @ K.T


def ukf_update(m, P, y):
    X = sigma(m, P)
    Y = X[:, :1]  # h(x) = x1
    mu_y = wm @ Y
    S = sum(wc[i] * np.outer(Y[i] - mu_y, Y[i] - mu_y) for i in range(2 * n + 1)) + R
    C = sum(wc[i] * np.outer(X[i] - m, Y[i] - mu_y) for i in range(2 * n + 1))
    K = C @ np.linalg.inv(S)
    return m + K @ (np.array([y]) - mu_y), P - K @ S @ K.T


for name, rhs, upd in [("EKF", ekf_rhs, ekf_update), ("UKF", ukf_rhs, ukf_update)]:
    res = run(rhs, upd)
    print(f"const {name}_REFERENCE: [(usize, [f64; 2], [f64; 3]); 4] = [")
    for k in [1, 50, 120, 199]:
        m, P = res[k]
        print(f"    ({k}, [{float(m[0])!r}, {float(m[1])!r}], [{float(P[0,0])!r}, {float(P[0,1])!r}, {float(P[1,1])!r}]),")
    print("];")
