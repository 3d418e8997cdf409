"""The Blender half of the command line, shared by ``python -m posecontrol`` and
``blender -b [scene.blend] -c posecontrol ...``.

``configure`` adds ``run --blend/--render`` and the ``bake`` subcommand to the core parser.
This module imports bpy only inside the hooks, so the core command line works without it.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import replace
from pathlib import Path

from ..cli import EXIT_CANCELLED, add_budget_options, flag_count, flag_type, main
from ..core.synthesis import scale_budget
from ..core.validation import InputError

CLI_ID = "posecontrol"
_handle = None


def configure(sub, *, register=None) -> None:
    """Add ``run --blend/--render`` and ``bake`` to the command line's subparsers;
    ``register`` registers the extension where Blender has not (``python -m posecontrol``)."""
    run = sub.choices["run"]
    group = run.add_argument_group("Blender (needs bpy)")
    group.add_argument("--blend", action="store_true",
                       help="also write scene.blend: the creature rig, its graph, the "
                       "synthesized pose assets and controller, and the bake")
    group.add_argument("--render", action="store_true",
                       help="render the clip (PNG frames, clip.mp4) and strobe.png (implies "
                       "--blend)")
    _render_options(group)
    run.set_defaults(after_run=[*run.get_default("after_run"), after_run], register=register)

    bake = sub.add_parser("bake", help="synthesize from the graph stored on an armature in a "
                          ".blend, bake it and save (needs bpy)")
    bake.add_argument("blend", help=".blend file holding the armature")
    bake.add_argument("--armature", required=True, help="name of the armature object")
    bake.add_argument("--out", help="save to this .blend instead of overwriting the input")
    add_budget_options(bake, "trials", "seed", "threads",
                       seed="override the seed stored on the armature",
                       threads="simulation threads (default: per core)")
    bake.add_argument("--render", metavar="DIR", help="also render the clip and strobe here")
    _render_options(bake)
    bake.set_defaults(func=cmd_bake, register=register, cancellable=True)


def _render_options(parser) -> None:
    parser.add_argument("--engine", choices=("workbench", "eevee", "cycles"), default=None,
                        help="render engine (default: the scene's own; scenes run --blend "
                        "builds use Workbench)")
    parser.add_argument("--resolution", type=flag_type(flag_count, "--resolution"), nargs=2,
                        default=None, metavar=("W", "H"),
                        help="frame size (default: the scene's own; scenes run --blend "
                        "builds are 1920 x 1080)")
    parser.add_argument("--fps", type=flag_type(flag_count, "--fps"), default=25,
                        help="scene frame rate for the bake")
    parser.add_argument("--render-step", type=flag_type(flag_count, "--render-step"), default=2,
                        help="render every n-th baked frame (the clip plays at fps / n)")


def _ensure_registered(register) -> None:
    import bpy

    if register is not None and not hasattr(bpy.types.Object, "posecontrol"):
        register()


def build_scene(synthesis, recipe=None, *, fps: int = 25, register=None):
    """A fresh scene with the creature's rig, stage, the recipe (its graph's poses as pose
    assets linked to the states, objective, search) and the baked result. ``recipe`` is the
    one that was run (seed and budget as searched), so that Synthesize Motion in the scene
    reproduces ``synthesis``; a derived recipe's unwound graph is stored as its base's
    synthesized cycle, unwound, with its blend check (what the scene cannot redo is returned
    as a warning)."""
    import bpy

    from . import synthesis as synthesis_ui
    from .bake import frame_times
    from .creatures import add_stage, build_armature
    from .recipes import store_recipe
    from .render import bundled_look
    from .rig import read_rig

    bpy.ops.wm.read_homefile(app_template="", use_empty=True)
    _ensure_registered(register)
    scene = bpy.context.scene
    bundled_look(scene)
    scene.render.fps, scene.render.fps_base = fps, 1.0
    scene.frame_start = 1
    controller = synthesis.controller
    ob = build_armature(controller.creature)
    add_stage(ob)
    warning = None
    if recipe is not None and recipe.graph.topology in ("cyclic", "linear"):
        store_recipe(ob, recipe)
    elif recipe is not None and synthesis.base is not None:
        store_recipe(ob, recipe, base_graph=synthesis.base.controller.graph)
    elif recipe is not None:
        warning = (f"scene.blend holds the result but not the {recipe.graph.topology} graph "
                   "of a derived recipe: re-synthesize it with 'posecontrol run'")
    rig = read_rig(ob)
    result = synthesis_ui.apply_result(bpy.context, ob, rig, synthesis)
    scene.frame_end = scene.frame_start + len(frame_times(controller.horizon, fps)) - 1
    return scene, ob, result, warning


def render_outputs(scene, ob, out: Path, args) -> dict:
    from . import render

    started = time.perf_counter()
    used = render.setup(scene, engine=args.engine,
                        resolution=tuple(args.resolution) if args.resolution else None)
    frames = render.render_frames(scene, out / "frames", step=args.render_step)
    fps = scene.render.fps / scene.render.fps_base / args.render_step
    clip = render.encode_mp4(frames, out / "clip.mp4", fps=fps)
    strobe = render.filmstrip(scene, ob, out / "strobe.png")
    return {"frames": str(out / "frames"), "frame_count": len(frames),
            "clip": str(clip) if clip else None, "strobe": str(strobe),
            "render_engine": used["engine"], "render_resolution": used["resolution"],
            "render_s": round(time.perf_counter() - started, 2)}


def after_run(args, recipe, synthesis, out: Path) -> dict:
    if not (args.blend or args.render):
        return {}
    import bpy

    started = time.perf_counter()
    search = replace(recipe.search, seed=synthesis.controller.seed)
    if args.trials:
        search = scale_budget(search, args.trials)
    scene, ob, result, warning = build_scene(synthesis, replace(recipe, search=search),
                                             fps=args.fps, register=args.register)
    blend = out.resolve() / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    summary = {"blend": str(blend), "armature": ob.name, "action": result.action.name,
               "bake_s": round(time.perf_counter() - started, 2)}
    if warning:
        summary["warnings"] = [*synthesis.summary.get("warnings", []), warning]
    if args.render:
        summary.update(render_outputs(scene, ob, out.resolve(), args))
    return summary


def cmd_bake(args) -> int:
    import bpy

    from ..core.progress import ProgressPrinter
    from . import synthesis as synthesis_ui
    from .controller import outcome_line
    from .recipes import read_request

    blend = Path(args.blend)
    if not blend.is_file():
        problem = "is a folder, not a .blend file" if blend.is_dir() else "no such .blend file"
        raise InputError(blend, "file", problem)
    if args.out and Path(args.out).is_dir():
        raise InputError(args.out, "--out", "is a folder; name the .blend file to save")
    try:
        bpy.ops.wm.open_mainfile(filepath=str(blend.resolve()))
    except RuntimeError as exc:
        raise InputError(blend, "file", f"Blender cannot open it: {exc}".strip()) from None
    _ensure_registered(args.register)
    ob = bpy.data.objects.get(args.armature)
    if ob is None or ob.type != "ARMATURE":
        print(f"posecontrol: error: {args.blend} has no armature {args.armature!r}",
              file=sys.stderr)
        return 2
    if args.seed is not None:
        ob.posecontrol.seed = args.seed
    if args.threads is not None:
        ob.posecontrol.threads = args.threads
    request = read_request(ob, trials=args.trials)
    job = synthesis_ui.Job(request, echo=ProgressPrinter(ob.name))
    job.cancel = args.cancel  # Ctrl-C here is the Esc of the panel
    job.run()
    if job.cancel.is_set():
        print(f"posecontrol: cancelled; {args.blend} was left as it was", file=sys.stderr)
        return EXIT_CANCELLED
    if job.error is not None:
        print(f"posecontrol: error: synthesis failed: {job.error}", file=sys.stderr)
        return 1
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = args.fps, 1.0
    result = synthesis_ui.apply_result(bpy.context, ob, request.rig, job.synthesis)
    target = Path(args.out or args.blend).resolve()
    bpy.ops.wm.save_as_mainfile(filepath=str(target))
    summary = {**job.synthesis.summary, "gait_check_text": result.gait_text,
               "blend": str(target), "armature": ob.name, "action": result.action.name,
               "controller": result.controller.name}
    print(f"posecontrol: {ob.name} {outcome_line(result, job.synthesis.summary)}",
          file=sys.stderr)
    for warning in filter(None, result.warnings.split("\n")):
        print(f"posecontrol: warning: {warning}", file=sys.stderr)
    if args.render:
        summary.update(render_outputs(scene, ob, Path(args.render).resolve(), args))
    print(json.dumps(summary))
    return 0


def command(argv) -> int:
    """``blender -c posecontrol ARGS``: Blender passes the arguments after the id."""
    return main(list(argv), extensions=[configure])


def register():
    global _handle
    import bpy

    _handle = bpy.utils.register_cli_command(CLI_ID, command)


def unregister():
    global _handle
    import bpy

    if _handle is not None:
        bpy.utils.unregister_cli_command(_handle)
        _handle = None
