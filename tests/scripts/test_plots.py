"""The scripts' own figures: robustness success rates stay within [0, 100] %,
and the swing-up's cost curve names the solver's phases where they change."""

import numpy as np
import pytest

from script_modules import script_module


@pytest.fixture
def plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    yield plt
    plt.close("all")


def test_robustness_lines_stay_within_0_and_100_percent(plt):
    robustness = script_module("robustness")
    levels = [0.0, 0.25, 0.5, 0.75, 1.0]
    rates = {"PD": [1, 1, 1, 1, 1], "LQR": [1, 1, 0, 0, 0], "iLQR+TVLQR": [1, 1, 1, 1, 1], "MPC": [1, 0, 0, 0, None]}
    summary = {f"{task}/{c}": {"task": task, "controller": c,
                               "success_by_level": {f"{lv:g}": r for lv, r in zip(levels, rs)}}
               for task in ("hold", "balance") for c, rs in rates.items()}
    fig = robustness.robustness_figure(summary, levels)
    axes = fig.axes
    assert len(axes) == 2
    for ax in axes:
        assert ax.get_ylim() == (0.0, 100.0), f"{ax.get_title()}: y axis {ax.get_ylim()}"
        lines = ax.get_lines()
        assert len(lines) == len(rates)
        for line in lines:
            ys = np.asarray(line.get_ydata(), dtype=float)
            ys = ys[np.isfinite(ys)]
            assert ys.min() >= 0.0 and ys.max() <= 100.0, f"{ax.get_title()} {line.get_label()}: {ys}"
            assert not line.get_clip_on(), f"{line.get_label()}: markers on 0 and 100 % would be cut in half"
        # Coinciding lines stay apart sideways, within half a level step.
        xs = np.array([line.get_xdata() for line in lines], dtype=float)
        assert np.all(np.ptp(xs, axis=0) > 0) and np.all(np.abs(xs - levels).max() < 0.125)
    assert axes[1].get_shared_y_axes().joined(axes[0], axes[1]), "the panels' success axes are not shared"


def _history(phases):
    costs = {"unconstrained": 5e4, "box": 1e2, "restart": 3e4}
    out, it = [], 0
    for phase, n in phases:
        for k in range(n):
            out.append({"iteration": it, "phase": phase, "cost": costs[phase] / (1 + k)})
            it += 1
    return out


def test_swingup_cost_curve_marks_the_restart(plt):
    swingup = script_module("swingup")
    fig, ax = plt.subplots()
    swingup.draw_cost_history(ax, _history([("unconstrained", 2), ("box", 148), ("restart", 100)]))
    labels = [line.get_label() for line in ax.get_lines() if not line.get_label().startswith("_")]
    assert [lb.split(":")[0] for lb in labels] == ["unconstrained", "box", "restart"], labels
    texts = [t.get_text() for t in ax.texts]
    assert "restart at 150" in texts and "box at 2" in texts, texts
    # A dotted line where the restart starts, between iterations 149 and 150.
    marks = [line for line in ax.get_lines() if line.get_linestyle() == ":"]
    assert any(np.allclose(line.get_xdata(), 149.5) for line in marks), [line.get_xdata() for line in marks]
    fig.canvas.draw()
    legend = ax.get_legend()
    assert legend is not None and legend.get_title().get_text() == "solver phase"
    box, frame = legend.get_window_extent(), ax.get_window_extent()
    assert box.x0 >= frame.x0 - 1 and box.x1 <= frame.x1 + 1 and box.y0 >= frame.y0 - 1 and box.y1 <= frame.y1 + 1, (
        f"legend {box} outside the cost axes {frame}")


def test_swingup_cost_curve_of_one_phase_has_no_marks(plt):
    swingup = script_module("swingup")
    fig, ax = plt.subplots()
    swingup.draw_cost_history(ax, _history([("box", 30)]))
    assert not ax.texts and not [line for line in ax.get_lines() if line.get_linestyle() == ":"]
