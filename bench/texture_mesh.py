"""Texture recovery and meshing per 640x480 frame (issue 17): time of the shipped net in ONNX
Runtime (edge.infer.texture.Restorer, grey and RGB) and of the classical baseline, and of a
screened Poisson mesh (edge.mesh.poisson) of a 640x480 frame's cloud of a sphere at
0.56-0.66 m (every pixel, and every second pixel as ``[points] stride = 2`` gives) and of a
full frame of a tilted plane at 0.6 m (every second pixel: 76,800 points, a frame's most).

    .venv/bin/python -m bench.texture_mesh [--repeats 5] [--threads 1]

Medians of ``--repeats`` runs after one warm-up; the load average is printed with them (the
machine is shared: the figures are noisy). Meshing needs the [mesh] extra (PyMeshLab).
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench._common import machine, md_table, write_json
from edge.core.config import TextureConfig
from edge.infer.session import SessionConfig, load_model
from edge.infer.texture import Restorer, open_texture
from models.texture_eval import classical_restore

H, W = 480, 640


def _median_ms(fn: Any, repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return round(1000 * statistics.median(times), 1)


def _plane_cloud() -> Any:
    from edge.geometry.refraction import FlatPortRig
    from edge.sim.flatport_scene import pixel_rays, plane_scene
    from tests.unit.mesh.mesh_scenes import SphereCloud

    rig = FlatPortRig.parallel(W, H)
    px = pixel_rays(rig.left, np.arange(0, H, 2, dtype=np.float64), W, 1)[:, ::2].reshape(-1, 2)
    o, d = rig.left.backproject(px)
    p = plane_scene(0.6).points(o, d)
    p = p[np.isfinite(p).all(axis=1)].astype(np.float32)
    return SphereCloud(p, np.full(p.shape, 128, np.uint8), 0)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--meshes", type=int, nargs="+", choices=(1, 2, 0), default=[1, 2, 0],
                    help="sphere clouds of step 1, 2; 0 the full-frame plane")  # fmt: skip
    ap.add_argument("--json", type=Path, default=None, help="default bench/results/...")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    grey = rng.integers(0, 256, (H, W), dtype=np.uint8)
    rgb = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    rows: list[list[str]] = []
    doc: dict[str, Any] = {"machine": machine(), "threads": args.threads}
    cfg = SessionConfig(threads=args.threads)
    for name in ("texture", "texture_pattern", "texture_unsup"):
        model = load_model(name)
        g, c = Restorer(model, (H, W), cfg), Restorer(model, (H, W, 3), cfg)
        doc[name] = {
            "grey_ms": _median_ms(lambda g=g: g(grey), args.repeats),
            "rgb_ms": _median_ms(lambda c=c: c(rgb), args.repeats),
        }
        rows.append([f"{name} net, grey", f"{doc[name]['grey_ms']}"])
        rows.append([f"{name} net, RGB (3 planes)", f"{doc[name]['rgb_ms']}"])
    t = TextureConfig()  # the [texture] defaults: the chain the runtime runs
    stage = open_texture(t.model, args.threads, t.pattern_model)
    chain = " + ".join(m.path.stem for m in stage.models)
    doc["default_chain"] = {
        "models": chain,
        "grey_ms": _median_ms(lambda: stage(grey), args.repeats),
    }
    rows.append([f"[texture] default ({chain}), grey", f"{doc['default_chain']['grey_ms']}"])
    doc["classical_ms"] = _median_ms(lambda: classical_restore(grey), args.repeats)
    rows.append(["classical (top-hat mask + Telea inpainting), grey", f"{doc['classical_ms']}"])
    try:
        from edge.mesh.poisson import MeshParams, mesh_points
        from tests.unit.mesh.mesh_scenes import sphere_cloud
    except ImportError as exc:  # pragma: no cover - without the [mesh] extra
        print(f"meshing skipped: {exc}")
    else:
        for step in args.meshes:
            cloud = sphere_cloud((W, H), step=step) if step else _plane_cloud()
            prm = MeshParams(threads=args.threads)
            out: dict[str, Any] = {}

            def run(cloud: Any = cloud, prm: MeshParams = prm, out: dict[str, Any] = out) -> None:
                m = mesh_points(cloud.points, cloud.colours, params=prm)
                assert m is not None
                out["vertices"], out["depth"] = len(m.vertices), m.depth

            ms = _median_ms(run, max(1, args.repeats // 2))
            key = f"mesh_step{step}" if step else "mesh_plane"
            doc[key] = {"points": len(cloud.points), "ms": ms, **out}
            what = f"sphere, step {step}" if step else "full-frame plane, step 2"
            rows.append([f"mesh: {len(cloud.points)} points ({what}), Poisson depth "
                         f"{out['depth']}, {out['vertices']} vertices", f"{ms}"])  # fmt: skip
    doc["load_avg_after"] = machine()["load_avg"]
    print(md_table(["640x480, per frame", "ms (median)"], rows, "lr"))
    print(f"load average before {doc['machine']['load_avg']}, after {doc['load_avg_after']}")
    print(f"wrote {write_json('texture_mesh', doc, args.json)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
