"""The suite's pictures: one PNG per group of axes, success rate (top row) and linear-velocity tracking error
(bottom row) per axis, one line per policy (solid: randomized, dashed: nominal); the drive axes are categorical."""

from __future__ import annotations

from pathlib import Path

from legged_lbc.eval.suite_report import AXIS_LABEL

FIGURES = {"terrain_difficulty": ["hills", "steps", "stairs_up", "stairs_down"], "speed_tracking": ["speed"],
           "push_latency": ["push", "latency"], "friction_payload_noise": ["friction", "payload", "noise"],
           "unseen_drives": ["drive_flat", "drive_stairs"]}
METRICS = (("success_rate", "success rate"), ("mean_lin_vel_error", "lin vel error [m/s]"))


def plot_report(report: dict, out_dir: Path) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from legged_lbc.eval.compare import policy_labels

    rows, policies = report["rows"], report["policies"]
    labels = [lab.removesuffix(".pt").removesuffix(".onnx") for lab in policy_labels(policies)]
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    written = []
    for fig_name, axes_names in FIGURES.items():
        axes_names = [a for a in axes_names if any(r["axis"] == a for r in rows)]
        if not axes_names:
            continue
        fig, axs = plt.subplots(2, len(axes_names), figsize=(4.2 * len(axes_names), 6.0), squeeze=False)
        for col, axis in enumerate(axes_names):
            values = list(dict.fromkeys(r["value"] for r in rows if r["axis"] == axis))
            categorical = any(isinstance(v, str) for v in values)
            for row_i, (key, label) in enumerate(METRICS):
                ax = axs[row_i, col]
                for i, p in enumerate(policies):
                    for protocol, style in (("randomized", "-"), ("nominal", "--")):
                        pts = [r for r in rows if r["axis"] == axis and r["policy"] == p and r["protocol"] == protocol]
                        if pts:
                            xs = [values.index(r["value"]) if categorical else r["value"] for r in pts]
                            ax.plot(xs, [r[key] for r in pts], style, marker="o", color=colors[i % len(colors)],
                                    label=f"{labels[i]} ({protocol})")
                if categorical:
                    ax.set_xticks(range(len(values)), [str(v) for v in values], rotation=15, fontsize=7)
                ax.set_xlabel(AXIS_LABEL.get(axis, axis))
                ax.set_ylabel(label)
                if key == "success_rate":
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
