"""One .blend file of a batch bake, in a process of its own (``posecontrol bake-all`` starts
one per file, so no Blender state carries from one shot to the next):

    python -m posecontrol.blender.batch SHOT.blend SAVE_AS.blend [--trials N] [--seed S]
        [--threads T] [--fps F]

Every armature with a graph stored on it (states in its Pose Control panel) is synthesized
and baked, as ``bake`` does for one; the file is saved as SAVE_AS (the command line renames
it into place). The last line of stdout is the summary as JSON; exit 0 baked, 1 a synthesis
failed, 2 the file cannot be baked (no such file, no armature with a graph).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path


def bake_file(source: Path, save_as: Path, *, trials=None, seed=None, threads=None,
              fps=None) -> dict:
    import bpy

    from . import register, unregister

    bpy.ops.wm.open_mainfile(filepath=str(source.resolve()))
    register()
    try:
        return _bake_open_file(source, save_as, trials=trials, seed=seed, threads=threads,
                               fps=fps)
    finally:
        unregister()  # bpy 4.5 crashes at exit with the extension's classes registered


def _bake_open_file(source: Path, save_as: Path, *, trials, seed, threads, fps) -> dict:
    import bpy

    from ..core.progress import ProgressPrinter
    from . import synthesis as synthesis_ui
    from .controller import outcome_line
    from .recipes import read_request

    armatures = [ob for ob in bpy.data.objects
                 if ob.type == "ARMATURE" and len(ob.posecontrol.states)]
    if not armatures:
        raise LookupError(f"{source}: no armature has a graph stored on it (states in its "
                          f"Pose Control panel)")
    scene = bpy.context.scene
    if fps is not None:
        scene.render.fps, scene.render.fps_base = fps, 1.0
    baked = []
    for ob in armatures:
        started = time.perf_counter()
        if seed is not None:
            ob.posecontrol.seed = seed
        if threads is not None:
            ob.posecontrol.threads = threads
        request = read_request(ob, trials=trials)
        job = synthesis_ui.Job(request, echo=ProgressPrinter(f"{source.name} {ob.name}"))
        job.run()
        if job.error is not None:
            raise RuntimeError(f"{ob.name}: synthesis failed: {job.error}")
        result = synthesis_ui.apply_result(bpy.context, ob, request.rig, job.synthesis)
        summary = job.synthesis.summary
        baked.append({"armature": ob.name, "action": result.action.name,
                      "controller": result.controller.name,
                      "outcome": outcome_line(result, summary),
                      "score": summary.get("score"), "fell": summary.get("fell"),
                      "diverged": summary.get("diverged"),
                      "gait_check_text": result.gait_text,
                      "warnings": [w for w in result.warnings.split("\n") if w],
                      "seed": summary.get("seed"), "trials": summary.get("trials"),
                      "bake_s": round(time.perf_counter() - started, 2)})
    bpy.ops.wm.save_as_mainfile(filepath=str(save_as.resolve()))
    return {"file": str(source), "saved_as": str(save_as), "armatures": baked}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m posecontrol.blender.batch",
                                description=__doc__.splitlines()[0])
    p.add_argument("source", type=Path)
    p.add_argument("save_as", type=Path)
    for flag in ("--trials", "--seed", "--threads", "--fps"):
        p.add_argument(flag, type=int)
    args = p.parse_args(argv)
    if not args.source.is_file():
        print(f"posecontrol: error: {args.source}: [file] no such .blend file", file=sys.stderr)
        return 2
    try:
        summary = bake_file(args.source, args.save_as, trials=args.trials, seed=args.seed,
                            threads=args.threads, fps=args.fps)
    except LookupError as exc:
        print(f"posecontrol: error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # noqa: BLE001 (one line for the batch's table)
        print(f"posecontrol: error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    print(json.dumps(summary), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
