"""``--record video``: one MP4 per episode from the env's viewer camera, through every attempt.

The env runs with ``render_mode="rgb_array_list"``: each ``render()`` returns the viewer frames kept
through the attempts since the last call (``ClutterClearEnv.VIEWER_FPS`` per simulated second) and a
fresh one of now, so the video plays the approach, close, lift and hold in simulated time, and its last
frame shows the table after the last attempt. Frames stream into the encoder as they come (an episode's
frames are never all in memory). Needs the ``video`` extra (imageio + imageio-ffmpeg).
"""

from __future__ import annotations

from pathlib import Path

from grasp_bench.errors import ConfigError

__all__ = ["VideoRecorder", "open_video_writer"]


def open_video_writer(path: Path, fps: int):
    """An imageio-ffmpeg writer of H.264 MP4 at ``fps``; ConfigError naming the extra when missing."""
    try:
        import imageio.v2 as imageio
        import imageio_ffmpeg  # noqa: F401  (the ffmpeg binary imageio uses)
    except ImportError as exc:
        raise ConfigError("--record video needs imageio and imageio-ffmpeg: pip install 'grasp-bench[video]'") from exc
    path.parent.mkdir(parents=True, exist_ok=True)
    # macro_block_size 8: the viewer's 640 x 360 is a multiple of 8 (the default 16 would resize it);
    # a fixed quality and one thread keep the file the same for the same frames.
    return imageio.get_writer(str(path), fps=fps, codec="libx264", quality=7, macro_block_size=8,
                              ffmpeg_log_level="error", output_params=["-threads", "1"])


class VideoRecorder:
    """Writes ``<folder>/<episode>.mp4`` for every recorded episode."""

    render_mode = "rgb_array_list"

    def __init__(self, folder: Path, fps: int | None = None):
        self.folder = Path(folder)
        self.fps = fps
        self._env = None
        self._writer = None
        self.paths: list[Path] = []
        """The videos written so far."""

    def _take_frames(self) -> None:
        for frame in self._env.render() or []:
            self._writer.append_data(frame)

    def start_episode(self, env, name: str, info: dict) -> None:
        """Open the episode's MP4 and write the reset's frame."""
        if env.render_mode != self.render_mode:
            raise ConfigError(f"--record video needs the env made with render_mode={self.render_mode!r}, "
                              f"got {env.render_mode!r}")
        self._env = env
        fps = self.fps or env.unwrapped.VIEWER_FPS
        path = self.folder / f"{name}.mp4"
        self._writer = open_video_writer(path, fps)
        self.paths.append(path)
        self._take_frames()

    def before_step(self, observation, action) -> None:
        """Nothing: the frames of a step come with its render()."""

    def after_step(self, row: dict) -> None:
        """Write the frames of the attempt just run and the one of now."""
        self._take_frames()

    def end_episode(self) -> None:
        """Close the MP4."""
        if self._writer is not None:
            self._writer.close()
        self._writer = self._env = None
