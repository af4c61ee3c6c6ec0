"""A depth estimator written in Python, compared with paper-eq24 on the paper's case #2.

The estimator is exact-ls in numpy (the minimiser of the paper's criterion (19) over the
last n_pc measured frames: eqs. 17-18 are affine in the inverse depth, so the minimiser
is a closed form), followed by the median of its last m values. It is registered by name
and run by `vsloss.run_experiment` beside the built-in `paper-eq24`, on the same noise
realisations. Prints both RMSE values and, when matplotlib is installed, plots the
RMSE-over-time curves to compare_custom.png.

    python python/examples/compare_custom.py [runs]
"""

import sys

import numpy as np

import vsloss


class MedianExactLs:
    """exact-ls in numpy, then the median of the last ``m`` depths of each point."""

    name = "median-exact-ls"

    def __init__(self, n_pc=10, m=5):
        self.n_pc = n_pc
        self.m = m
        self.windows = {}
        self.history = {}

    def depth(self, window, R, t, feature, f):
        """z = sum_j (b_X^2 + b_Y^2) / sum_j (b_X (X - a_X) + b_Y (Y - a_Y)), or None."""
        x, y = feature
        num = den = 0.0
        for Rj, tj, (xj, yj) in window:
            h = Rj.T @ R  # rotation of H_C(tj)/C(t)
            T = -h.T @ (Rj.T @ (t - tj))  # T = -R^T t of H_C(tj)/C(t)
            q = h.T @ np.array([xj / f, yj / f, 1.0])
            a_x, a_y = f * q[0] / q[2], f * q[1] / q[2]
            b_x = f * T[0] - f * q[0] * T[2] / q[2]
            b_y = f * T[1] - f * q[1] * T[2] / q[2]
            num += b_x * b_x + b_y * b_y
            den += b_x * (x - a_x) + b_y * (y - a_y)
        if num < 1e-9 or den <= 0.0:
            return None
        return num / den

    def update(self, obs):
        f = obs["focal"]
        R = np.array(obs["odometry"]["rotation"])
        t = np.array(obs["odometry"]["position"])
        out = []
        for i, feature in enumerate(obs["features"]):
            window = self.windows.setdefault(i, [])
            if feature is None:
                out.append("not_measured")
                continue
            full = len(window) == self.n_pc
            z = self.depth(window, R, t, feature, f) if full else None
            window.append((R, t, feature))
            if len(window) > self.n_pc:
                del window[0]
            if z is None:
                out.append("degenerate_motion" if full else "too_few_frames")
                continue
            h = self.history.setdefault(i, [])
            h.append(z)
            if len(h) > self.m:
                del h[0]
            out.append(float(np.median(h)))
        return out


# Case #2 of the paper: 2 px of pixel noise, 5 % odometry noise, n_pc = 25.
CASE_2 = """
name = "compare-custom"
seed = 2
runs = {runs}
rmse_window = [2.5, 20.0]
[base.scenario]
depth_in_l = "true"
[base.sensors]
pixel_sigma = 2.0
odometry_sigma = 0.05
[base.estimator]
name = "paper-eq24"
n_pc = 25
[[case]]
name = "paper-eq24"
[[case]]
name = "median-exact-ls"
estimator = {{ name = "median-exact-ls", n_pc = 25, m = 5 }}
"""


def main(runs=20, plot=True):
    vsloss.register_estimator(
        "median-exact-ls", lambda params, ctx: MedianExactLs(params.get("n_pc", 25), params.get("m", 5))
    )
    result = vsloss.run_experiment(CASE_2.format(runs=runs), progress=False)
    summary = result["summary"]
    rmse = dict(zip(summary["case"], summary["point0_rmse_m"]))
    for case, value in rmse.items():
        print(f"{case:>16}: RMSE {value:.4g} m over {runs} runs")
    if plot:
        try:
            import matplotlib

            matplotlib.use("Agg")
            import matplotlib.pyplot as plt
        except ImportError:
            print("matplotlib is not installed: no plot")
            return rmse
        fig, ax = plt.subplots(figsize=(7, 4))
        for case, s in result["samples"].items():
            first = s["point"] == 0
            ax.semilogy(s["time_s"][first], s["error_rms_m"][first], label=case)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("depth RMSE over runs, point 0 [m]")
        ax.legend()
        fig.savefig("compare_custom.png", dpi=120, bbox_inches="tight")
        print("wrote compare_custom.png")
    return rmse


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 20)
