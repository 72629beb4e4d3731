"""Videos of a rollout: its qpos replayed off-screen in native MuJoCo, the failed joints' bodies
turned red from their onsets (eval.py --video)."""
from __future__ import annotations

import math
import os
from typing import Sequence

import numpy as np


def render_video(path_stem: str, model, qpos: np.ndarray, fps: float, width: int = 480,
                 height: int = 360, camera: str = "track", max_fps: float = 20.0,
                 failed: Sequence = ()) -> str:
  """Replays qpos [T, nq] (sampled at `fps`) in native MuJoCo off-screen, every k-th sample so the
  video runs at <= max_fps in real time; writes path_stem.mp4 (imageio + ffmpeg) or path_stem.gif.
  failed: (model joint name, onset s) pairs: the geoms of each joint's body turn red from its onset.

  Raises RuntimeError with a one-line reason where no off-screen GL context can be made.
  """
  import warnings
  import mujoco
  try:
    with warnings.catch_warnings():
      warnings.simplefilter("ignore")  # glfw warns about the missing DISPLAY before failing
      renderer = mujoco.Renderer(model, height, width)
  except Exception as e:  # no GL platform (MUJOCO_GL unset without a display, missing EGL/OSMesa)
    gl = os.environ.get("MUJOCO_GL", "unset")
    disp = "set" if os.environ.get("DISPLAY") else "unset"
    raise RuntimeError(f"no off-screen OpenGL context (MUJOCO_GL={gl}, DISPLAY={disp}: "
                       f"{type(e).__name__}); set MUJOCO_GL=egl (or osmesa) to render") from None
  stride = max(1, int(math.ceil(fps / max_fps)))
  qpos = qpos[::stride]
  fps = fps / stride
  d = mujoco.MjData(model)
  frames = []
  marks = [(np.flatnonzero(model.geom_bodyid == model.jnt_bodyid[mujoco.mj_name2id(
      model, mujoco.mjtObj.mjOBJ_JOINT, name)]), onset) for name, onset in failed]
  saved = model.geom_rgba.copy(), model.geom_matid.copy()
  try:
    cam = camera if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera) >= 0 else -1
    for k, q in enumerate(qpos):
      if not np.all(np.isfinite(q)):
        break
      for geoms, onset in marks:
        if k / fps >= onset:
          model.geom_rgba[geoms] = (0.9, 0.1, 0.1, 1.0)
          model.geom_matid[geoms] = -1
      d.qpos[:] = q
      mujoco.mj_forward(model, d)
      renderer.update_scene(d, camera=cam)
      frames.append(renderer.render().copy())
  finally:
    renderer.close()
    model.geom_rgba[:], model.geom_matid[:] = saved
  if not frames:
    raise RuntimeError("nothing to render (no finite state)")
  try:
    import imageio.v2 as imageio
    try:
      path = path_stem + ".mp4"
      imageio.mimwrite(path, frames, fps=fps, macro_block_size=1)
      return path
    except Exception:
      path = path_stem + ".gif"
      imageio.mimwrite(path, frames, duration=1.0 / fps)
      return path
  except ImportError:
    from PIL import Image
    path = path_stem + ".gif"
    imgs = [Image.fromarray(f) for f in frames]
    imgs[0].save(path, save_all=True, append_images=imgs[1:], duration=int(round(1000 / fps)), loop=0)
    return path
