"""Benchmark: a variation slider moved in Blender -> blend -> re-simulated 5-s clip -> keys
rewritten in the design action (the whole live loop of Figure 11, property update included).

``bench_slider_rebake()`` needs ``bpy`` (it registers the extension if it is not yet);
``python -m benchmarks.bench_design`` runs it alone and prints one JSON line.
The palette is made of perturbed copies of a short synthesis's controller: the timing does
not depend on the gaits' quality, only on the clip's length and the rig.
"""

from __future__ import annotations

import json
import time

import numpy as np

TARGET_MS = 100.0  # the budget for one slider change on a 5-s clip


def bench_slider_rebake(*, creature: str = "walker", horizon: float = 5.0, trials: int = 20,
                        members: int = 9, repeats: int = 30) -> dict:
    import bpy

    from posecontrol import blender
    from posecontrol.blender import blend
    from posecontrol.blender.controller import stored_controller
    from posecontrol.core.blend import ControllerSpace

    if not hasattr(bpy.types.Object, "posecontrol"):
        blender.register()
    bpy.ops.wm.read_homefile(app_template="")
    bpy.context.scene.render.fps = 25
    bpy.ops.posecontrol.add_creature(creature=creature)
    ob = bpy.context.active_object
    s = ob.posecontrol
    s.horizon, s.threads = horizon, 1
    bpy.ops.posecontrol.synthesize(trials=trials)
    nominal = stored_controller(s.results[0])
    d = s.design
    rng = np.random.default_rng(0)
    with ControllerSpace(nominal) as cs:
        x = cs.vector(nominal)
        axes = [cs.controller(np.clip(x + 0.05 * (cs.upper - cs.lower)
                                      * rng.standard_normal(len(x)), cs.lower, cs.upper))
                for _ in range(members)]
    with blend.suspended():
        for i, axis in enumerate(axes):
            item = d.variations.add()
            item.name = f"Variation {i + 1}"
            item.controller_json = json.dumps(axis.to_dict())
    d.nominal_json = json.dumps(nominal.to_dict())
    d.token = blend.new_token()
    blend.rebake_blend(bpy.context, ob)  # builds the cached space and the design action
    wall = []
    for k in np.linspace(0.0, 1.0, repeats):
        item = d.variations[int(k * (members - 1))]
        t = time.perf_counter()
        item.weight = float(k)  # the update callback re-simulates and re-bakes
        wall.append(1e3 * (time.perf_counter() - t))
    frames = len(next(iter(next(iter(d.action.layers[0].strips[0].channelbags)).fcurves))
                 .keyframe_points)
    actions = len(bpy.data.actions)
    wall = np.array(wall)
    return {
        "bench": "slider_rebake", "creature": creature, "horizon_s": horizon,
        "frames": frames, "members": members, "repeats": repeats,
        "blender": ".".join(map(str, bpy.app.version)),
        "total_ms_median": round(float(np.median(wall)), 3),
        "total_ms_max": round(float(wall.max()), 3),
        "actions_after": actions,
        "target_ms": TARGET_MS, "within_target": bool(np.median(wall) <= TARGET_MS),
    }


if __name__ == "__main__":
    print(json.dumps(bench_slider_rebake()))
