"""`pcvr bench requires`: pcvr models only what a scene requires, shown with figures.

Three questions, each answered from the real code paths:

* **Bytes read per node per colour scheme.** Every node of each bundled scan (data/*.laz, built
  with services.loader.build into bench/cache/ as `pcvr build` does) is read by the loader's own
  :func:`services.loader.service.write_node`; the record batch its ``Dataset.read_node`` call
  returns is kept, and the bytes of its column buffers (zero-copy views of the memory-mapped
  Arrow file: the only bytes of the node the loader touches) are summed, beside the bytes of the
  whole node (every column) and the bytes written to the shared-memory slot (and uploaded).
* **G-buffer targets and GPU memory per combination of post passes** (fill, SSAO, EDL, blur; and
  MSAA, the compute point path): a real pipeline is configured with each, and the targets its
  g-buffer holds are listed with their bytes as allocated (``GBuffer.targets``).
* **Shader variants compiled, and what a disabled technique costs per frame.** The programs a
  fresh pipeline has compiled after one frame, for the all-off default and for each technique
  on; then, for each technique, the frame time of a pipeline that had it on and turned it off
  against a pipeline that never had it and a second one that never had it (the A/A spread: the
  noise), same points, same eyes, frames interleaved in a shuffled order. The figure is the CPU
  time of all the process's threads per glFinish'd frame (llvmpipe rasterises in them), best of N:
  on a shared machine wall time mostly measures the queue. The bare GL_POINTS floor of the same
  points beside it.

Measures only; figures go into bench/RESULTS.md by hand.
"""

from __future__ import annotations

import argparse
import itertools
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SCANS = ("vol_total.laz", "autzen_trim.laz", "simple.copc.laz")
POST = ("fill", "ssao", "edl", "blur")
#: techniques whose cost when disabled is measured: (label, config changes over the default)
TECHNIQUES = (
    ("hidden mesh", {"hidden_mesh": True}),
    ("reverse painter's", {"reverse_painter": True}),
    ("single-pass stereo", {"single_pass_stereo": True}),
    ("adaptive size", {"point_size": "adaptive"}),
    ("round points", {"round_points": True}),
    ("paraboloids", {"paraboloids": True}),
    ("EDL", {"edl": True}),
    ("SSAO", {"ssao": True}),
    ("filling", {"fill": True}),
    ("blurring", {"blur": True}),
    ("msaa 4x", {"msaa": 4}),
    ("compute path", {"point_path": "compute"}),
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--frames", type=int, default=8, help="measured rounds of the disabled-technique frames (best of)")
    p.add_argument(
        "--scan",
        default=str(ROOT / "data" / "autzen_trim.laz"),
        help="the scan whose every node is drawn in the frame-time rounds (built once into bench/cache/)",
    )
    p.add_argument("--quick", action="store_true", help="one scan, two rounds (smoke run)")


# -- (a) bytes read per node -------------------------------------------------------------------
def buffer_bytes(batch) -> int:
    """Bytes of an Arrow record batch's column buffers (what reading all of them touches)."""
    return sum(b.size for col in batch.columns for b in col.buffers() if b is not None)


def node_reads(ds, scheme: str) -> list[tuple[tuple[str, ...], int, int, int]]:
    """Per node: (columns the loader read, their bytes, the whole node's bytes, slot bytes), from
    the loader's own ``write_node`` (its ``read_node`` call is recorded, nothing else changes)."""
    from protocol.point_layout import SlotLayout
    from services.loader.service import write_node

    seen = []
    real = ds.read_node

    def recording(node, columns=None):
        batch = real(node, columns)
        seen.append(batch)
        return batch

    buf = memoryview(bytearray(SlotLayout("rgba8", int(ds.nodes.own_count.max())).nbytes))
    ds.read_node = recording
    try:
        rows = []
        for node in range(len(ds.nodes)):
            seen.clear()
            count, layout, _, _ = write_node(ds, node, scheme, buf)
            (batch,) = seen
            whole = buffer_bytes(real(node))
            rows.append((tuple(batch.schema.names), buffer_bytes(batch), whole, SlotLayout(layout, count).nbytes))
        return rows
    finally:
        del ds.read_node


def bytes_table(scans) -> list[dict]:
    from bench.render_scenes import cached_dataset
    from protocol.point_layout import SCHEME_COLUMNS

    out = []
    for scan in scans:
        ds = cached_dataset(ROOT / "data" / scan, quiet=True)
        try:
            for scheme in SCHEME_COLUMNS:
                rows = node_reads(ds, scheme)
                cols = rows[0][0]
                assert all(r[0] == cols for r in rows)
                read, whole, slot = (float(np.mean([r[k] for r in rows])) for k in (1, 2, 3))
                out.append(
                    {
                        "scan": scan,
                        "points": int(ds.meta.point_count),
                        "nodes": len(ds.nodes),
                        "scheme": scheme,
                        "columns": cols,
                        "all_columns": len(ds.schema.names),
                        "read_per_node": read,
                        "whole_node": whole,
                        "slot_per_node": slot,
                        "read_total": int(sum(r[1] for r in rows)),
                    }
                )
        finally:
            ds.close()
    return out


# -- (b) g-buffer targets ----------------------------------------------------------------------
def gbuffer_table(ctx, eye) -> list[dict]:
    from bench.render_sweep import DEFAULT
    from services.render.pipeline import PointPipeline

    combos = [dict(zip(POST, on)) for on in itertools.product((False, True), repeat=4)]
    combos.sort(key=lambda c: (sum(c.values()), [not c[p] for p in POST]))
    combos += [{"msaa": 4}, {"msaa": 4, **{p: True for p in POST}}, {"point_path": "compute"}]
    pipe = PointPipeline(ctx, eye, DEFAULT, capacity_points=16)
    out = []
    try:
        for changes in combos:
            pipe.configure(dict(DEFAULT, **changes))
            targets = pipe.gbuf.targets()
            on = [k if k in POST else f"{k}={v}" for k, v in changes.items() if v]
            out.append(
                {
                    "passes": "+".join(on) or "none",
                    "targets": [t.name for t in targets],
                    "bytes": sum(t.nbytes for t in targets),
                }
            )
    finally:
        pipe.release()
    return out


# -- (c) variants and the cost of a disabled technique -----------------------------------------
def variant_names(pipe) -> list[str]:
    """The compiled programs of a pipeline: file name and the defines that are switched on."""
    names = []
    for name, defines in pipe.programs._progs:
        on = [k for k, v in defines if v is True]
        val = [f"{k}={v}" for k, v in defines if not isinstance(v, bool) and k not in ("COLOR_TABLES", "EXPECT_LAYOUT")]
        names.append(name + ("[" + ",".join(val + on) + "]" if val or on else ""))
    return sorted(names)


def disabled_cost(ctx, frames: int, scan: Path) -> dict:
    from bench.render_scenes import EYE_SIZE, eye_views, real_scan
    from bench.render_sweep import DEFAULT, Floor, upload_scene
    from services.render.pipeline import PointPipeline
    from services.render.point_renderer import NodeDraws

    scene = real_scan(scan)
    ids = np.arange(len(scene.pos))
    points = int(sum(len(p) for p in scene.pos))
    eyes = eye_views(scene, hidden=True)  # the HMD always gives its mesh; off must ignore it
    draws = NodeDraws(ids, np.full(len(ids), DEFAULT["point_size_px"], np.float32))

    def make(cfg):
        p = PointPipeline(ctx, EYE_SIZE, cfg, capacity_points=points + 1024, max_nodes=len(ids) + 16)
        upload_scene(p, scene, ids)
        return p

    never = make(DEFAULT)
    never.render(eyes, draws)
    base_variants = variant_names(never)
    control = make(DEFAULT)  # a second one: the A/A spread is the noise the differences are read against
    runs = {"never had it": never, "never had it (2nd)": control}
    rows = []
    for label, changes in TECHNIQUES:
        p = make(dict(DEFAULT, **changes))
        p.render(eyes, draws)
        ctx.finish()
        on_variants = variant_names(p)
        fresh = make(dict(DEFAULT, **changes))  # compiled from scratch: what this technique compiles
        fresh.render(eyes, draws)
        fresh_variants = variant_names(fresh)
        fresh.release()
        p.configure(DEFAULT)
        runs[label] = p
        rows.append(
            {
                "technique": label,
                "variants_on": fresh_variants,
                "added_on": sorted(set(fresh_variants) - set(base_variants)),
                "cached_after_off": len(on_variants),
            }
        )
    floor = Floor(ctx, scene, ids, DEFAULT["point_size_px"])
    fns = {k: (lambda p=p: p.render(eyes, draws)) for k, p in runs.items()}
    fns["bare GL_POINTS floor"] = lambda: floor.render(eyes)
    wall = {k: [] for k in fns}
    work = {k: [] for k in fns}
    for fn in fns.values():
        fn()
        ctx.finish()
    order = list(fns)
    rng = np.random.default_rng(0)
    for _ in range(frames):
        rng.shuffle(order)  # no pipeline always follows the same one
        for k in order:
            fn = fns[k]
            t, c = time.perf_counter(), time.process_time()
            fn()
            ctx.finish()
            wall[k].append((time.perf_counter() - t) * 1e3)
            work[k].append((time.process_time() - c) * 1e3)  # all threads: llvmpipe's work, not the queue
    for p in runs.values():
        p.release()
    floor.release()
    best = {k: float(np.min(v)) for k, v in work.items()}
    median = {k: float(np.median(v)) for k, v in work.items()}
    best_wall = {k: float(np.min(v)) for k, v in wall.items()}
    for r in rows:
        r["off_ms"] = best[r["technique"]]
        r["off_median_ms"] = median[r["technique"]]
        r["off_wall_ms"] = best_wall[r["technique"]]
    return {
        "points": points,
        "eye": EYE_SIZE,
        "base_variants": base_variants,
        "never_ms": best["never had it"],
        "never_median_ms": median["never had it"],
        "never_wall_ms": best_wall["never had it"],
        "control_ms": best["never had it (2nd)"],
        "floor_ms": best["bare GL_POINTS floor"],
        "scan": Path(scan).name,
        "rows": rows,
    }


def main(args: argparse.Namespace) -> int:
    import moderngl

    from bench.render_scenes import EYE_SIZE

    log = lambda s: print(s, flush=True)
    scans = SCANS[:1] if args.quick else SCANS
    frames = 2 if args.quick else args.frames
    log("(a) bytes read per node per colour scheme (loader's write_node on each built scan)")
    bt = bytes_table(scans)
    log(
        f"{'scan':>16} {'scheme':>14} {'columns read':<34} {'read B/node':>12} {'whole B/node':>13} {'read':>6} {'slot B/node':>12}"
    )
    for r in bt:
        log(
            f"{r['scan']:>16} {r['scheme']:>14} {','.join(r['columns']):<34} {r['read_per_node']:>12,.0f} "
            f"{r['whole_node']:>13,.0f} {100 * r['read_per_node'] / r['whole_node']:>5.1f}% {r['slot_per_node']:>12,.0f}"
        )
    ctx = moderngl.create_standalone_context(backend="egl", require=450)
    try:
        log(
            f"\n(b) g-buffer targets per combination of passes, {EYE_SIZE[0]}x{EYE_SIZE[1]} per eye ({ctx.info['GL_RENDERER']})"
        )
        gt = gbuffer_table(ctx, EYE_SIZE)
        log(f"{'passes':>26} {'MiB':>7}  targets")
        for r in gt:
            log(f"{r['passes']:>26} {r['bytes'] / 2**20:>7.2f}  {', '.join(r['targets'])}")
        log(
            f"\n(c) shader variants and the frame cost of a disabled technique ({Path(args.scan).name}, every node; "
            f"CPU ms of all threads per glFinish'd frame, best of {frames})"
        )
        dc = disabled_cost(ctx, frames, Path(args.scan))
    finally:
        ctx.release()
    log(f"default (all off): {len(dc['base_variants'])} programs: {', '.join(dc['base_variants'])}")
    log(
        f"{'technique':>20} {'variants on':>11} {'added when on':<44} {'off after on':>13} {'never had it':>13} {'diff':>7}"
    )
    for r in dc["rows"]:
        d = r["off_ms"] - dc["never_ms"]
        log(
            f"{r['technique']:>20} {len(r['variants_on']):>11} {', '.join(r['added_on']) or '-':<44} "
            f"{r['off_ms']:>13.2f} {dc['never_ms']:>13.2f} {100 * d / dc['never_ms']:>+6.1f}%"
        )
    aa = dc["control_ms"] - dc["never_ms"]
    log(
        f"{'A/A control':>20} {'':>11} {'(a second pipeline that never had any)':<44} {dc['control_ms']:>13.2f} {dc['never_ms']:>13.2f} {100 * aa / dc['never_ms']:>+6.1f}%"
    )
    log(f"bare GL_POINTS floor of the same {dc['points']:,} points: {dc['floor_ms']:.2f} ms")
    rgb = [r for r in bt if r["scheme"] == "rgb" and r["scan"] == scans[0]][0]
    none_ = next(r for r in gt if r["passes"] == "none")
    worst = max(abs(r["off_ms"] - dc["never_ms"]) / dc["never_ms"] for r in dc["rows"])
    noise = abs(aa) / dc["never_ms"]
    log(
        f"\nheadline: rgb reads {100 * rgb['read_per_node'] / rgb['whole_node']:.0f}% of a node's bytes "
        f"({', '.join(rgb['columns'])}) on {rgb['scan']}; no post pass: {len(none_['targets'])} targets, "
        f"{none_['bytes'] / 2**20:.1f} MiB; the all-off pipeline compiles {len(dc['base_variants'])} programs; "
        f"a disabled technique changes the frame by at most {100 * worst:.1f}% (A/A: {100 * noise:.1f}%; best of {frames})"
    )
    return 0
