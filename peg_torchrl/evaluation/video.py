"""Videos of episodes rendered offscreen (``MUJOCO_GL=egl`` on a headless machine): a
close-up camera on the peg and the hole beside a panel with the time, the current action,
the commanded and the measured wrench and the insertion depth.

Frames go through torchrl's :class:`~torchrl.record.VideoRecorder` (used standalone: it
collects ``pixels`` entries and hands the clip to a logger's ``log_video`` on
:meth:`~torchrl.record.VideoRecorder.dump`). The default logger here,
:class:`VideoFileWriter`, writes an MP4 through ``imageio``/``imageio-ffmpeg`` (the
``[video]`` extra; its wheel carries an ffmpeg binary) or, without them, a GIF through
Pillow. torchrl's own ``CSVLogger(video_format="mp4")`` works as well where ``torchcodec``
and the system FFmpeg libraries are installed: pass it as ``logger=``.

Only the frames that go into the video are rendered (every ``skip``-th control step plus
the first and the last of each episode): rendering costs far more than a physics step.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Optional

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.envs.utils import step_mdp

#: Action names for the panel (the paper's indices).
ACTION_LABELS = ("push + wiggle", "push", "wiggle", "neither")
FORMATS = ("auto", "mp4", "gif")


class RendererUnavailableError(RuntimeError):
    """Offscreen rendering does not work here (no EGL/OSMesa/GLFW context)."""


def encoder_available() -> bool:
    """True when MP4s can be written (imageio with an ffmpeg executable)."""
    try:
        import imageio  # noqa: F401
        import imageio_ffmpeg

        imageio_ffmpeg.get_ffmpeg_exe()
    except Exception:
        return False
    return True


def renderer_status() -> Optional[str]:
    """``None`` when offscreen rendering works here, else why not (for skips and errors)."""
    try:
        from dm_control import mujoco as dm_mujoco

        physics = dm_mujoco.Physics.from_xml_string(
            "<mujoco><worldbody><geom type='sphere' size='0.1'/></worldbody></mujoco>")
        physics.render(8, 8)
        physics.free()
    except Exception as exc:
        return (f"offscreen rendering failed with MUJOCO_GL={os.environ.get('MUJOCO_GL')!r} "
                f"({type(exc).__name__}: {exc}); set MUJOCO_GL=egl and install the EGL/Mesa runtime "
                "(Debian: libegl1 libgl1-mesa-dri libegl-mesa0)")
    return None


@dataclass
class VideoResult:
    path: str
    format: str
    frames: int
    episodes: int
    fps: float
    width: int
    height: int
    episode_steps: list
    successes: list

    def to_dict(self) -> dict:
        return asdict(self)


class VideoFileWriter:
    """A ``log_video`` sink for :class:`~torchrl.record.VideoRecorder`: writes the clip to
    ``path`` as MP4 (``fmt="mp4"``, needs imageio-ffmpeg) or GIF (``fmt="gif"``, Pillow).
    ``fmt="auto"`` picks MP4 when an encoder is installed."""

    def __init__(self, path, fmt: str = "auto", fps: float = 25.0):
        if fmt not in FORMATS:
            raise ValueError(f"video format {fmt!r} is invalid: expected one of {FORMATS}")
        if fmt == "auto":
            fmt = "mp4" if encoder_available() else "gif"
        if fmt == "mp4" and not encoder_available():
            raise RuntimeError("video.format=mp4 needs imageio and imageio-ffmpeg (pip install "
                               "'peg-torchrl[video]'), or use video.format=gif")
        self.format, self.fps = fmt, float(fps)
        self.path = Path(path).with_suffix("." + fmt)
        self.frames = 0

    def log_video(self, name: str, video: torch.Tensor, step: Optional[int] = None, **kwargs) -> None:
        """``video``: uint8 ``[1, T, 3, H, W]`` (what ``VideoRecorder.dump`` passes)."""
        frames = video.reshape(-1, *video.shape[-3:]).permute(0, 2, 3, 1).contiguous().numpy()
        fps = float(kwargs.get("fps", self.fps))
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(f".{self.path.stem}.tmp{self.path.suffix}")
        if self.format == "mp4":
            import imageio

            with imageio.get_writer(tmp, format="FFMPEG", fps=fps, codec="libx264", macro_block_size=1,
                                    pixelformat="yuv420p", ffmpeg_log_level="error") as writer:
                for frame in frames:
                    writer.append_data(frame)
        else:
            from PIL import Image

            images = [Image.fromarray(f) for f in frames]
            images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                           duration=max(20, round(1000 / fps)), loop=0, disposal=1, optimize=False)
        os.replace(tmp, self.path)
        self.frames = len(frames)


class PegFrameRenderer:
    """Renders one frame of a simulation: a close-up of the peg and hole (MuJoCo's offscreen
    renderer through dm_control) and, with ``panel``, a side panel drawn with Pillow.

    Args:
        height, width: size of the camera image (pixels); the panel adds ``height * 0.6``
            pixels of width. Even sizes keep H.264 happy.
        camera: ``"closeup"`` (a camera aimed at the hole mouth from 30° above) or the name
            of a camera of the model (``"overview"``).
    """

    def __init__(self, height: int = 360, width: int = 480, camera: str = "closeup", panel: bool = True):
        if height < 32 or width < 32:
            raise ValueError(f"video size {width}x{height} is invalid: expected at least 32x32 pixels")
        self.height, self.width = 2 * (int(height) // 2), 2 * (int(width) // 2)
        self.camera, self.panel = camera, panel
        self.panel_width = 2 * (int(self.height * 0.6) // 2) if panel else 0
        self._cams: dict[int, Any] = {}

    @property
    def frame_shape(self) -> tuple[int, int, int]:
        return self.height, self.width + self.panel_width, 3

    def _camera_image(self, physics) -> np.ndarray:
        if self.camera != "closeup":
            return physics.render(self.height, self.width, camera_id=self.camera)
        from dm_control.mujoco.engine import MovableCamera

        cam = self._cams.get(id(physics))
        if cam is None:
            cam = MovableCamera(physics, height=self.height, width=self.width)
            cam.set_pose(lookat=np.array([0.0, 0.0, 0.004]), distance=0.06, azimuth=120.0, elevation=-30.0)
            self._cams[id(physics)] = cam
        return cam.render()

    def __call__(self, physics, info: dict) -> np.ndarray:
        """An RGB uint8 frame ``[H, W, 3]``; ``info``: ``t`` (s), ``episode``, ``action``
        (index or ``None``), ``commanded_wrench``, ``wrench`` (6 each), ``depth`` (mm),
        ``hole_depth_mm``, ``outcome`` (text or ``None``)."""
        try:
            image = self._camera_image(physics)
        except Exception as exc:
            raise RendererUnavailableError(renderer_status() or f"rendering failed: {exc}") from exc
        if not self.panel:
            return np.ascontiguousarray(image)
        return np.concatenate([image, self._panel(info)], axis=1)

    def _panel(self, info: dict) -> np.ndarray:
        from PIL import Image, ImageDraw, ImageFont

        w, h = self.panel_width, self.height
        img = Image.new("RGB", (w, h), (24, 26, 30))
        draw = ImageDraw.Draw(img)
        size = max(8, h // 30)
        try:
            font = ImageFont.load_default(size=size)
        except TypeError:  # Pillow < 10.1
            font = ImageFont.load_default()
        line = int(size * 1.35)
        y = 4
        head = f"t = {info['t']:6.2f} s   episode {info['episode']}"
        draw.text((6, y), head, fill=(235, 235, 235), font=font)
        y += line + 2
        action = info.get("action")
        for k, name in enumerate(ACTION_LABELS):
            on = action == k
            draw.rectangle([6, y, w - 6, y + line - 2], fill=(60, 140, 90) if on else (45, 48, 54))
            draw.text((10, y), f"{k} {name}", fill=(255, 255, 255) if on else (150, 150, 150), font=font)
            y += line
        y += 4

        def bars(title, values, labels, scales):
            nonlocal y
            draw.text((6, y), title, fill=(200, 200, 200), font=font)
            y += line
            mid = w // 2 + 10
            for value, label, scale in zip(values, labels, scales):
                draw.text((6, y), f"{label} {value:+7.2f}", fill=(220, 220, 220), font=font)
                frac = float(np.clip(value / scale, -1, 1)) if scale else 0.0
                x1 = mid + 2 + int(frac * (w - mid - 10) / 2) + (w - mid - 10) // 2
                x0 = mid + 2 + (w - mid - 10) // 2
                draw.rectangle([min(x0, x1), y + 2, max(x0, x1), y + line - 4], fill=(90, 150, 220))
                y += line
            y += 2

        cmd = np.asarray(info["commanded_wrench"], dtype=float)
        bars("commanded (N, N·m)", [cmd[2], cmd[3], cmd[4]], ["Fz", "Mx", "My"], [15.0, 0.15, 0.15])
        meas = np.asarray(info["wrench"], dtype=float)
        bars("wrist sensor (N, N·m)", list(meas[:5]), ["Fx", "Fy", "Fz", "Mx", "My"],
             [15.0, 15.0, 15.0, 0.3, 0.3])
        depth, full = float(info["depth"]), float(info.get("hole_depth_mm") or 20.0)
        draw.text((6, y), f"depth {depth:6.2f} / {full:g} mm", fill=(220, 220, 220), font=font)
        y += line
        if y + 8 < h:
            draw.rectangle([6, y, w - 6, y + 6], outline=(120, 120, 120))
            draw.rectangle([6, y, 6 + int((w - 12) * min(1.0, depth / full)), y + 6], fill=(220, 170, 60))
            y += 12
        if info.get("outcome"):
            draw.text((6, min(y, h - line)), info["outcome"], fill=(255, 210, 90), font=font)
        return np.asarray(img)


def record_video(make_env: Callable[[], Any], policy, path, episodes: int = 2, seed: int = 0,
                 fps: Optional[float] = 25.0, height: int = 360, width: int = 480, fmt: str = "auto",
                 panel: bool = True, camera: str = "closeup", logger=None) -> VideoResult:
    """Record ``episodes`` episodes of ``policy`` into one video at ``path`` (the suffix
    follows the format).

    ``make_env``: builds an unbatched env of the task (``make_env(seed=..., num_envs=None)``
    from :func:`peg_torchrl.envs.make_env`); it is reseeded with ``seed``. ``fps``: frames
    per second of video time; one frame every ``round(1 / (fps * dt))`` control steps keeps
    the video in real time. ``logger``: anything with torchrl's ``log_video`` (default a
    :class:`VideoFileWriter`). Raises :class:`RendererUnavailableError` when offscreen
    rendering does not work here."""
    from torchrl.record import VideoRecorder

    if episodes < 1:
        raise ValueError(f"episodes={episodes!r} is invalid: expected >= 1")
    problem = renderer_status()
    if problem is not None:
        raise RendererUnavailableError(problem)
    env = make_env()
    if env.batch_size:
        raise ValueError(f"record_video needs an unbatched env, got batch size {tuple(env.batch_size)}")
    base = getattr(env, "base_env", env)
    if getattr(base, "simulations", None) is None:
        env.close()
        raise RendererUnavailableError(f"video needs the simulated env (env=sim), got {type(base).__name__}: "
                                       "there is no simulation to render")
    config = base.config
    dt = config.episode.control_timestep_s
    skip = max(1, round(1.0 / (fps * dt))) if fps else 1
    real_fps = 1.0 / (skip * dt)
    writer = logger if logger is not None else VideoFileWriter(path, fmt, real_fps)
    renderer = PegFrameRenderer(height, width, camera, panel)
    recorder = VideoRecorder(logger=writer, tag=Path(path).stem, in_keys=["pixels"], skip=1, make_grid=False,
                             fps=round(real_fps))
    env.set_seed(seed)
    steps_per_episode, successes = [], []
    with torch.no_grad(), torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        for k in range(episodes):
            td = env.reset()
            info = _info(td, None, 0.0, k + 1, config.geometry.hole_depth_mm)
            recorder(TensorDict({"pixels": torch.from_numpy(renderer(base.physics, info))}))
            step = 0
            while True:
                td = policy(td)
                td = env.step(td)
                step += 1
                nxt = td["next"]
                done = bool(nxt["done"].any())
                if step % skip == 0 or done:
                    action = td["action"]
                    index = int(action.argmax()) if action.numel() > 1 else None
                    outcome = None
                    if done:
                        outcome = (f"inserted in {step * dt:.2f} s" if bool(nxt["terminated"].any())
                                   else f"not inserted after {step * dt:.2f} s")
                    info = _info(nxt, index, step * dt, k + 1, config.geometry.hole_depth_mm, outcome)
                    recorder(TensorDict({"pixels": torch.from_numpy(renderer(base.physics, info))}))
                if done:
                    steps_per_episode.append(step)
                    successes.append(bool(nxt["terminated"].any()))
                    break
                td = step_mdp(td, keep_other=True)
    n_frames = len(recorder.obs)
    recorder.dump()
    env.close()
    shape = renderer.frame_shape
    out_path = getattr(writer, "path", Path(path))
    return VideoResult(path=str(out_path), format=getattr(writer, "format", "logger"), frames=n_frames,
                       episodes=episodes, fps=real_fps, width=shape[1], height=shape[0],
                       episode_steps=steps_per_episode, successes=successes)


def expected_frames(episode_steps: list[int], skip: int) -> int:
    """Frames :func:`record_video` writes for episodes of these lengths (steps): the reset
    frame, every ``skip``-th step and the last step of each."""
    return sum(1 + math.ceil(n / skip) for n in episode_steps)


def _info(td, action, t, episode, hole_depth_mm, outcome=None) -> dict:
    return {"t": t, "episode": episode, "action": action,
            "commanded_wrench": td["commanded_wrench"].reshape(-1).tolist(),
            "wrench": td["wrench"].reshape(-1).tolist(), "depth": float(td["depth"].reshape(-1)[0]),
            "hole_depth_mm": hole_depth_mm, "outcome": outcome}
