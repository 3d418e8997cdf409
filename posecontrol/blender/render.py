"""Headless renders of a baked scene: PNG frames, an MP4 clip, and a stroboscopic filmstrip
(poses at regular intervals over one wide still, like the paper's figures).

Renders use the scene's own engine and resolution, as F12 does; ``setup`` changes them only
when asked. Scenes the extension builds (``run --blend``, the demo) get ``bundled_look``:
1920x1080 in Workbench, which renders a frame in about a second here. Cycles (CPU) and EEVEE
are there on request; EEVEE compiles its shaders for 30-60 s on the first frame.
"""

from __future__ import annotations

import math
from pathlib import Path

import bpy
import numpy as np
from mathutils import Vector

ENGINES = {"workbench": ("BLENDER_WORKBENCH",), "cycles": ("CYCLES",),
           "eevee": ("BLENDER_EEVEE_NEXT", "BLENDER_EEVEE")}  # 4.2-4.5 name it EEVEE Next
BUNDLED_RESOLUTION = (1920, 1080)
SKY = (0.2, 0.21, 0.23)  # EEVEE / Cycles sky radiance: ambient light beside the 1.5 W/m^2 sun
CYCLES_SAMPLES = 32  # with denoising, clean enough for a clip at 1080p


def _set_media(settings, kind: str) -> None:
    if hasattr(settings, "media_type"):  # 5.x: image vs video is chosen first
        settings.media_type = kind


def set_engine(scene, engine: str) -> None:
    """``engine`` ("workbench", "eevee", "cycles") as the scene's render engine; Cycles
    renders on the CPU."""
    for identifier in ENGINES[engine]:
        try:
            scene.render.engine = identifier
            break
        except TypeError:  # this Blender names the engine otherwise
            continue
    if engine == "cycles":
        scene.cycles.device = "CPU"
        scene.cycles.samples = CYCLES_SAMPLES


def engine_name(scene) -> str:
    """The scene's engine as the command line names it (or Blender's identifier)."""
    return next((name for name, ids in ENGINES.items() if scene.render.engine in ids),
                scene.render.engine)


def bundled_look(scene) -> None:
    """How the scenes the extension builds render: Workbench at 1920x1080, studio light with
    the skins' colours and shadows, a pale sky."""
    set_engine(scene, "workbench")
    render = scene.render
    render.resolution_x, render.resolution_y = BUNDLED_RESOLUTION
    render.resolution_percentage = 100
    shading = scene.display.shading
    shading.light = "STUDIO"
    shading.color_type = "MATERIAL"
    shading.show_shadows = True
    shading.show_cavity = True
    scene.view_settings.view_transform = "Standard"  # the skins' colours as picked
    if scene.world is None:
        scene.world = bpy.data.worlds.new("posecontrol world")
    world = scene.world
    world.color = (0.9, 0.92, 0.95)  # Workbench's background
    # EEVEE and Cycles light with the world's node tree: a dim sky, so the sun draws shape
    if getattr(world, "node_tree", None) is None:
        world.use_nodes = True  # 4.x: nodes are opt-in (else the bright colour above lights)
    background = next((n for n in world.node_tree.nodes if n.type == "BACKGROUND"), None)
    if background is not None:
        background.inputs["Color"].default_value = (*SKY, 1.0)


def setup(scene, *, engine: str | None = None, resolution=None) -> dict:
    """Frames as PNG in the scene's own engine and resolution, or in ``engine`` and at
    ``resolution`` (width, height) where given; returns what the render will use."""
    render = scene.render
    if engine is not None:
        set_engine(scene, engine)
    if resolution is not None:
        render.resolution_x, render.resolution_y = resolution
        render.resolution_percentage = 100
    _set_media(render.image_settings, "IMAGE")
    render.image_settings.file_format = "PNG"
    render.image_settings.color_mode = "RGBA"
    scale = render.resolution_percentage / 100
    return {"engine": engine_name(scene),
            "resolution": [round(render.resolution_x * scale),
                           round(render.resolution_y * scale)]}


def render_frames(scene, folder: Path, *, step: int = 1, frames=None) -> list[Path]:
    """PNG frames of the scene's frame range (every ``step``-th, or just ``frames``)."""
    folder.mkdir(parents=True, exist_ok=True)
    chosen = list(frames) if frames is not None else list(
        range(scene.frame_start, scene.frame_end + 1, step))
    made = []
    old = scene.frame_current
    for i, frame in enumerate(chosen):
        scene.frame_set(frame)
        path = folder / f"frame_{i:04d}.png"
        scene.render.filepath = str(path)
        bpy.ops.render.render(write_still=True)
        made.append(path)
    scene.frame_set(old)
    return made


def encode_mp4(frames: list[Path], path: Path, *, fps: float) -> Path | None:
    """The PNG frames as an H.264 MP4, through a throw-away sequencer scene."""
    if not frames:
        return None
    first = bpy.data.images.load(str(frames[0]))
    width, height = first.size
    bpy.data.images.remove(first)
    scene = bpy.data.scenes.new("posecontrol encode")
    try:
        se = scene.sequence_editor_create()
        strips = se.strips if hasattr(se, "strips") else se.sequences  # 5.x renamed it
        strip = strips.new_image("frames", str(frames[0]), 1, 1)
        for extra in frames[1:]:
            strip.elements.append(extra.name)
        scene.frame_start, scene.frame_end = 1, len(frames)
        scene.render.fps, scene.render.fps_base = max(1, round(fps)), 1.0
        scene.render.resolution_x, scene.render.resolution_y = width, height
        scene.render.resolution_percentage = 100
        settings = scene.render.image_settings
        _set_media(settings, "VIDEO")
        settings.file_format = "FFMPEG"
        scene.render.ffmpeg.format = "MPEG4"
        scene.render.ffmpeg.codec = "H264"
        scene.render.filepath = str(path)
        _render_animation(scene)
        produced = sorted(path.parent.glob(path.stem + "*"))
        if path.exists():
            return path
        if produced:  # Blender appends the frame range to names without one
            produced[0].rename(path)
            return path
        return None
    finally:
        bpy.data.scenes.remove(scene)


def _render_animation(scene) -> None:
    window = bpy.context.window
    if window is not None:
        with bpy.context.temp_override(window=window, scene=scene):
            bpy.ops.render.render(animation=True, scene=scene.name)
    else:
        bpy.ops.render.render(animation=True, scene=scene.name)


def read_pixels(path: Path) -> np.ndarray:
    """An image file's pixels, (height, width, RGBA) floats, bottom row first."""
    image = bpy.data.images.load(str(path))
    try:
        width, height = image.size
        buf = np.empty(width * height * 4, dtype=np.float32)
        image.pixels.foreach_get(buf)
        return buf.reshape(height, width, 4)
    finally:
        bpy.data.images.remove(image)


def filmstrip(scene, ob, path: Path, *, count: int = 10, resolution=(1600, 400)) -> Path:
    """Poses at ``count`` moments over the clip, composited over one wide still from a
    camera that sees the whole path; later poses are drawn more opaque."""
    render = scene.render
    saved = (scene.camera, render.film_transparent, render.resolution_x, render.resolution_y,
             scene.frame_current)
    frames = np.linspace(scene.frame_start, scene.frame_end, count).round().astype(int)
    # The root's x over the clip, from the evaluated pose (whatever the rig's bone axes).
    xs, tops = [], []
    root = next(b for b in ob.data.bones if b.parent is None)
    skin = [c for c in ob.children if c.type == "MESH"]
    for frame in frames:
        scene.frame_set(int(frame))
        xs.append((ob.matrix_world @ ob.pose.bones[root.name].head).x)
        # the skin's top over the clip (a lamp's shade rises above its bones)
        tops.extend((c.matrix_world @ Vector(corner)).z - ob.location.z
                    for c in skin for corner in c.bound_box)
    heights = [max(b.head_local.z, b.tail_local.z) for b in ob.data.bones]
    top = max(max(heights) * 1.3, max(tops, default=0.0) * 1.1)
    cam_data = bpy.data.cameras.new("posecontrol strobe")
    cam_data.type = "ORTHO"
    aspect = resolution[0] / resolution[1]
    cam_data.ortho_scale = max(max(xs) - min(xs) + 2.0 * top, top * aspect)
    cam = bpy.data.objects.new("posecontrol strobe", cam_data)
    cam.location = (0.5 * (max(xs) + min(xs)), ob.location.y - 20.0,
                    ob.location.z + cam_data.ortho_scale / aspect / 2 - 0.1)
    cam.rotation_euler = (math.pi / 2, 0.0, 0.0)
    scene.collection.objects.link(cam)
    try:
        scene.camera = cam
        render.film_transparent = True
        render.resolution_x, render.resolution_y = resolution
        tmp = path.parent / f".{path.stem}_parts"
        parts = render_frames(scene, tmp, frames=[int(f) for f in frames])
        canvas = np.ones((resolution[1], resolution[0], 4), dtype=np.float32)
        for k, part in enumerate(parts):
            rgba = read_pixels(part)
            alpha = rgba[..., 3:4] * (0.35 + 0.65 * (k + 1) / len(parts))
            canvas[..., :3] = rgba[..., :3] * alpha + canvas[..., :3] * (1.0 - alpha)
            part.unlink()
        tmp.rmdir()
        image = bpy.data.images.new("posecontrol filmstrip", resolution[0], resolution[1],
                                    alpha=True)
        image.pixels.foreach_set(canvas.ravel())
        image.filepath_raw = str(path)
        image.file_format = "PNG"
        image.save()
        bpy.data.images.remove(image)
        return path
    finally:
        (scene.camera, render.film_transparent, render.resolution_x, render.resolution_y,
         current) = saved
        scene.frame_set(current)
        bpy.data.objects.remove(cam)
        bpy.data.cameras.remove(cam_data)
