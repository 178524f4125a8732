"""The suite's pictures: one PNG per axis, one line per policy (solid: randomized, dashed: nominal)."""

from __future__ import annotations

from pathlib import Path

AXIS_LABEL = {"hills": "hills amplitude [m]", "steps": "block height [m]", "stairs_up": "step height up [m]",
              "stairs_down": "step height down [m]", "speed": "commanded forward speed [m/s]",
              "push": "lateral push, 5 s [N]", "friction": "foot friction coefficient",
              "payload": "payload on the base [kg]", "noise": "observation noise [× training amplitude]"}
FIGURES = {"terrain_difficulty": ["hills", "steps", "stairs_up", "stairs_down"], "speed_tracking": ["speed"],
           "push_survival": ["push"], "friction_payload_noise": ["friction", "payload", "noise"]}


def plot_report(report: dict, out_dir: Path) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from legged_lbc.eval.suite import AXIS_METRIC, metric

    from legged_lbc.eval.compare import policy_labels

    rows, policies = report["rows"], report["policies"]
    labels = [lab.removesuffix(".pt").removesuffix(".onnx") for lab in policy_labels(policies)]
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    written = []
    for fig_name, axes_names in FIGURES.items():
        axes_names = [a for a in axes_names if any(r["axis"] == a for r in rows)]
        if not axes_names:
            continue
        fig, axs = plt.subplots(1, len(axes_names), figsize=(4.2 * len(axes_names), 3.4), squeeze=False)
        for ax, axis in zip(axs[0], axes_names):
            for i, p in enumerate(policies):
                for protocol, style in (("randomized", "-"), ("nominal", "--")):
                    pts = [r for r in rows if r["axis"] == axis and r["policy"] == p and r["protocol"] == protocol]
                    if pts:
                        ax.plot([r["value"] for r in pts], [metric(r, axis) for r in pts], style, marker="o",
                                color=colors[i % len(colors)], label=f"{labels[i]} ({protocol})")
            ax.set_xlabel(AXIS_LABEL.get(axis, axis))
            ax.set_ylabel(AXIS_METRIC.get(axis, ("", "success rate"))[1] or "success rate")
            if axis != "speed":
                ax.set_ylim(-0.05, 1.05)
            ax.set_title(axis)
            ax.grid(alpha=0.3)
        axs[0, 0].legend(fontsize=7, loc="best")
        fig.tight_layout()
        path = out_dir / f"{fig_name}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        written.append(path)
    return written
