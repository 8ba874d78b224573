"""What `pcvr bench render` prints and draws: the Markdown table, the headline figures, the plot
and the contact sheet.

Why the ratios and the images: on a shared machine absolute milliseconds drift from run to run,
the ratio of each technique to the default (and of the default to the bare floor) is what goes
into bench/RESULTS.md; the contact sheet shows what each row drew, so a technique that got
cheap by drawing nothing is seen at once.
"""

from __future__ import annotations

from pathlib import Path

from bench.render_sweep import EARLY_Z, POINT_PATHS, TECHNIQUES


def table(results: list[dict]) -> str:
    """Markdown: per technique and scene, wall ms (best of the rounds) and CPU ms of all threads,
    each with its ratio to the default; the ratio on CPU ms is the robust one on a shared machine."""
    labels = [lab for lab in ["bare GL_POINTS floor"] + [t[0] for t in TECHNIQUES] if lab in results[0]["rows"]]
    head = "| technique | " + " | ".join(r["name"].split(",")[0] + " wall / CPU ms (ratio)" for r in results) + " |"
    lines = [head, "|---|" + "---|" * len(results)]
    lines.append(
        "| points drawn (nodes) | " + " | ".join(f"{r['points'] / 1e6:.2f}M ({r['nodes']})" for r in results) + " |"
    )
    for lab in labels:
        cells = []
        for r in results:
            row, base = r["rows"][lab], r["rows"]["default"]
            cells.append(
                f"{row['ms']:.0f} ({row['ms'] / base['ms']:.2f}x) / {row['cpu_ms']:.0f} ({row['cpu_ms'] / base['cpu_ms']:.2f}x)"
            )
        lines.append(f"| {lab} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot(results: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [t[0] for t in TECHNIQUES if t[0] in results[0]["rows"]]
    fig, axes = plt.subplots(1, len(results), figsize=(5 * len(results), 5), sharey=False, squeeze=False)
    for ax, r in zip(axes[0], results):
        ms = [r["rows"][lab]["cpu_ms"] for lab in labels]
        colors = ["#4477aa" if r["rows"][lab]["table"] == 1 else "#cc6677" for lab in labels]
        ax.barh(labels, ms, color=colors)
        ax.axvline(r["rows"]["bare GL_POINTS floor"]["cpu_ms"], color="k", ls="--", label="bare GL_POINTS")
        ax.axvline(r["rows"]["bare GL_POINTS floor"]["cpu_ms"] * 1.15, color="grey", ls=":", label="1.15x floor")
        ax.set_title(f"{r['name']}\n{r['points'] / 1e6:.2f}M points", fontsize=9)
        ax.set_xlabel("CPU ms / frame, all threads (llvmpipe)")
        ax.invert_yaxis()
        ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def contact_sheet(results: list[dict], path: Path) -> None:
    """Left-eye image of every technique per scene, to check by eye what the numbers are for."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [t[0] for t in TECHNIQUES if t[0] in results[0]["rows"]]
    fig, axes = plt.subplots(len(results), len(labels), figsize=(1.6 * len(labels), 1.9 * len(results)), squeeze=False)
    for i, r in enumerate(results):
        for j, lab in enumerate(labels):
            ax = axes[i][j]
            img = r["images"][lab].astype(float) / 255
            ax.imshow(img[..., :3] * img[..., 3:] + 0.85 * (1 - img[..., 3:]))
            ax.set_xticks([])
            ax.set_yticks([])
            if i == 0:
                ax.set_title(lab, fontsize=6)
            if j == 0:
                ax.set_ylabel(r["name"].split(",")[0], fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=130)


def headlines(results: list[dict], ez: dict, scaling: list[dict], log) -> None:
    """The figures quoted in bench/RESULTS.md, one line each: compute against GL_POINTS at 1 px
    and at the adaptive sizes (M points/s of both eyes, the ratio),
    the default against the floor, render CPU time per node count, the early-z check."""
    for r in results:
        for what, gl_row, cs_row in POINT_PATHS:
            g, c = r["rows"][gl_row], r["rows"][cs_row]
            log(
                f"{r['name']}: {what}, both eyes: GL_POINTS {2 * g['points'] / g['ms'] / 1e3:.1f} M points/s "
                f"({g['ms']:.1f} ms wall, {g['cpu_ms']:.1f} ms CPU), compute "
                f"{2 * c['points'] / c['ms'] / 1e3:.1f} M points/s ({c['ms']:.1f} ms wall, {c['cpu_ms']:.1f} ms CPU): "
                f"compute = {g['ms'] / c['ms']:.2f}x GL_POINTS wall, {g['cpu_ms'] / c['cpu_ms']:.2f}x CPU"
                + "; compute stages, CPU ms: "
                + ", ".join(f"{n} {v:.1f}" for n, v in c.get("stages_cpu_ms", {}).items())
            )
    for r in results:
        d, f = r["rows"]["default"], r["rows"]["bare GL_POINTS floor"]
        log(
            f"{r['name']}: default pipeline = {d['cpu_ms'] / f['cpu_ms']:.2f}x the bare GL_POINTS floor in CPU ms "
            f"({d['ms'] / f['ms']:.2f}x wall; target <= 1.15x)"
        )
    if scaling is None:
        return
    log(
        "render CPU time per frame (best of 30): "
        + "; ".join(
            f"{s['nodes']} nodes: prep {s['prep_ms']:.2f} ms (median {s['prep_median_ms']:.2f}, thread CPU median "
            f"{s['prep_thread_ms']:.2f}, unsorted list "
            f"{s['unsorted_ms']:.2f}), render() incl. llvmpipe {s['cpu_ms']:.2f} ms, "
            f"NodeDraw list -> arrays {s['items_ms']:.2f} ms"
            for s in scaling
        )
    )
    if ez is None:
        return
    base = ez["rows"]["8 px points"]
    log(
        "early-z check, scene 1, 8 px points: "
        + "; ".join(
            f"{k} {ez['rows'][k]['cpu_ms']:.0f} ms CPU ({ez['rows'][k]['cpu_ms'] / base['cpu_ms']:.2f}x), "
            f"{ez['rows'][k]['ms']:.0f} ms wall"
            for k, _ in EARLY_Z
        )
    )
