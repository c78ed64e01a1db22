"""PNG plots of a campaign summary (matplotlib, Agg): P(detected by t) with Wilson bands, and the
histogram of detection times, one pair of files per mission."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def write_plots(summary: dict, out: str | Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    out = Path(out)
    paths = []
    for mission, ms in summary["missions"].items():
        many = len(ms["planners"]) > 3  # the legend then goes beside the plot, the bands fainter
        fig, ax = plt.subplots(figsize=(10, 4.5) if many else (7, 4.5), dpi=110)
        poses = 0
        for i, (planner, st) in enumerate(ms["planners"].items()):
            c = f"C{i}"
            bt = st["by_time"]
            t = np.concatenate(([0.0], bt["t_s"]))
            ax.step(t, [0.0, *bt["p"]], where="post", color=c,
                    label=f"{planner}: detected {st['detected']['k']}/{st['detected']['n']}")
            ax.fill_between(t, [0.0, *bt["lo"]], [0.0, *bt["hi"]], step="post", color=c, alpha=0.1 if many else 0.2,
                            linewidth=0)
            ec = st.get("expected_curves")
            if ec:
                te = ms["dt_s"] * np.arange(0, len(ec["mean"]) + 1)
                ax.plot(te, [0.0, *ec["mean"]], color=c, linestyle="--", linewidth=1)
                poses = ec["n"]
        if poses:  # one legend entry for every dashed curve
            ax.plot([], [], color="k", linestyle="--", linewidth=1, label=f"dashed: model P_k, mean of {poses} "
                                                                          "start poses")
        ax.set_xlabel("time since the start of the search (s)")
        ax.set_ylabel("P(detected by t)")
        ax.set_title(f"{mission}: {ms['trials']} paired trials, 95% Wilson bands")
        ax.set_xlim(0, ms["horizon_s"])
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
        if many:
            ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
        else:
            ax.legend(loc="upper left", fontsize=8)
        fig.tight_layout()
        p = out / f"{mission}-detection.png"
        fig.savefig(p)
        plt.close(fig)
        paths.append(str(p))

        fig, ax = plt.subplots(figsize=(10, 4.5) if many else (7, 4.5), dpi=110)
        bins = np.linspace(0, ms["horizon_s"], min(30, int(round(ms["horizon_s"] / ms["dt_s"]))) + 1)
        for i, (planner, st) in enumerate(ms["planners"].items()):
            ax.hist(st["detection_times_s"], bins=bins.tolist(), histtype="step", linewidth=1.5, color=f"C{i}",
                    label=f"{planner} ({st['detected']['n'] - st['detected']['k']} not detected "
                          f"by {ms['horizon_s']:g} s)")
        ax.set_xlabel("time to detection (s)")
        ax.set_ylabel("trials")
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_title(f"{mission}: detection times")
        if many:
            ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
        else:
            ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        p = out / f"{mission}-times.png"
        fig.savefig(p)
        plt.close(fig)
        paths.append(str(p))
    return paths
