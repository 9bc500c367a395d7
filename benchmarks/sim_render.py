"""Time the simulated RGB-D renderer: python benchmarks/sim_render.py [--frames N] [--scenes a,b].

Pinned scenes (``paper_workspace``, ``tiny``), seed 0, full 1280x720, the person pointing at P1
(settled, tremor on). Per scene, ms per frame (median) of ``Renderer.render`` for

* new pose: the camera moves a millimetre every frame (nothing static can be reused),
* same pose + person: the halted robot watching the person point (the demo's common case),
* same pose, no person: person and body out of view,
* world.render: ``SimWorld.render`` at 15 fps sim time (adds the person's mesh generation),

for the cached renderer and for the uncached reference (``Renderer(..., cache=False)``, every
frame from scratch) in the same process, and their ratio.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from labelbot.drivers.sim.render import Renderer
from labelbot.drivers.sim.scene import Scene
from labelbot.drivers.sim.world import SimWorld

FPS = 15.0


def _median_ms(fn, frames: int, warmup: int) -> float:
    for k in range(warmup):
        fn(k)
    times = []
    for k in range(warmup, warmup + frames):
        t0 = time.perf_counter()
        fn(k)
        times.append(time.perf_counter() - t0)
    return float(np.median(times) * 1000.0)


def bench_scene(name: str, frames: int) -> None:
    world = SimWorld(Scene.load(name), seed=0)
    world.set_dialog_state("P1", 0.0)
    t0_s = world.scene.person.move_s + world.scene.person.settle_s * 0.5
    world.step(t0_s)
    T = world.T_world_camera_true(t0_s)
    body = world.person.body()
    n = 2 * frames + 4
    meshes = [world.person.mesh(t0_s + k / FPS) for k in range(n)]

    def moved(k: int) -> np.ndarray:
        T_k = T.copy()
        T_k[0, 3] += 0.001 * (k + 1)
        return T_k

    rows = {}
    for label, cache in (("cached", True), ("uncached", False)):
        r = Renderer(world.scene, seed=0, cache=cache)
        r.render(T, person=meshes[0], body=body)       # build the static scenes, noise block
        rows[label] = {
            "new pose": _median_ms(lambda k: r.render(moved(k), seq=k, person=meshes[k], body=body), frames, 1),
            "same pose + person": _median_ms(lambda k: r.render(T, seq=k, person=meshes[k], body=body), frames, 2),
            "same pose, no person": _median_ms(lambda k: r.render(T, seq=k), frames, 1),
        }
    world.render(t0_s)
    world_ms = _median_ms(lambda k: world.render(t0_s + (k + 1) / FPS), frames, 2)

    print(f"{name} ({world.intrinsics.width}x{world.intrinsics.height}), ms per frame (median of {frames}):")
    print(f"  {'case':22s} {'cached':>8s} {'uncached':>9s} {'speed-up':>9s}")
    for case in rows["cached"]:
        a, b = rows["cached"][case], rows["uncached"][case]
        print(f"  {case:22s} {a:8.1f} {b:9.1f} {b / a:8.1f}x")
    print(f"  {'world.render (cached)':22s} {world_ms:8.1f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=8, help="timed frames per case")
    ap.add_argument("--scenes", default="paper_workspace,tiny", help="comma-separated scene names")
    args = ap.parse_args()
    for name in args.scenes.split(","):
        bench_scene(name.strip(), args.frames)


if __name__ == "__main__":
    main()
