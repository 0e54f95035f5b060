"""Videos: frames rendered offscreen (MUJOCO_GL=egl) through torchrl's VideoRecorder into an
MP4 (imageio-ffmpeg) or a GIF (Pillow), with the expected frame count; peg-eval video=true."""

import json

import pytest
import torch
from hydra import compose, initialize_config_module

from peg_torchrl.conf_schema import register
from peg_torchrl.envs import make_env
from peg_torchrl.evaluation.policies import make_policy
from peg_torchrl.evaluation.run import evaluate_config
from peg_torchrl.evaluation.video import (
    VideoFileWriter,
    encoder_available,
    expected_frames,
    record_video,
    renderer_status,
)

register()
torch.set_num_threads(1)
PROBLEM = renderer_status()
pytestmark = pytest.mark.skipif(PROBLEM is not None, reason=f"no offscreen renderer: {PROBLEM}")
TASK = {"geometry": {"hole_depth_mm": 3.0}, "episode": {"time_limit_s": 0.5}}


def smoke_env():
    return make_env(seed=0, clearance_um=50.0, task=TASK)


def count_frames(path):
    if path.suffix == ".gif":
        from PIL import Image

        with Image.open(path) as im:
            return im.n_frames, im.size
    import imageio.v3 as iio

    frames = list(iio.imiter(path))
    return len(frames), (frames[0].shape[1], frames[0].shape[0])


@pytest.mark.parametrize("fmt", ["gif", "mp4"])
def test_video_has_the_expected_frames(tmp_path, fmt):
    if fmt == "mp4" and not encoder_available():
        pytest.skip("imageio-ffmpeg is not installed (pip install 'peg-torchrl[video]')")
    env = smoke_env()
    policy = make_policy("push", env)
    # 0.5 s episodes at 100 Hz, fps 20 -> a frame every 5 steps: 1 + 50/5 = 11 frames each
    video = record_video(smoke_env, policy, tmp_path / "clip", episodes=2, fps=20, height=64, width=96,
                         fmt=fmt)
    assert video.episode_steps == [50, 50] and video.fps == pytest.approx(20.0)
    assert video.frames == expected_frames([50, 50], 5) == 22
    path = tmp_path / f"clip.{fmt}"
    assert video.path == str(path) and video.format == fmt
    n, size = count_frames(path)
    assert n == 22 and size == (video.width, video.height) == (96 + 38, 64)


def test_expected_frames_counts_the_last_partial_step():
    assert expected_frames([7], 3) == 1 + 3  # steps 3, 6 and the last (7)
    assert expected_frames([6, 1], 3) == (1 + 2) + (1 + 1)


def test_writer_rejects_an_unknown_format(tmp_path):
    with pytest.raises(ValueError, match="video format 'avi' is invalid"):
        VideoFileWriter(tmp_path / "x", fmt="avi")


def test_peg_eval_video_true(tmp_path):
    overrides = ["env.clearance_um=50", "env.task.geometry.hole_depth_mm=3",
                 "env.task.episode.time_limit_s=0.3", "policy=push", "n_episodes=1", "video=true",
                 "video_opts.episodes=1", "video_opts.fps=10", "video_opts.width=64", "video_opts.height=48",
                 "video_opts.format=gif", "plots=false", "progress=false"]
    with initialize_config_module(config_module="peg_torchrl.conf", version_base="1.3"):
        cfg = compose(config_name="eval", overrides=overrides)
    evaluate_config(cfg, tmp_path)
    data = json.loads((tmp_path / "eval.json").read_text())
    assert data["video"]["frames"] == expected_frames([30], 10) == 4
    assert count_frames(tmp_path / "video.gif")[0] == 4
