"""Movies of drawn frames: a GIF (Pillow, one palette for all frames) or an MP4 (ffmpeg), for every animation.

Both animations (the planar :func:`closedchain.report_figures.save_animation` and the spatial
:func:`closedchain.spatial.figures.save_spatial_animation`) draw their frames as (h, w, 4) RGBA arrays and hand
them here.
"""

from __future__ import annotations

import subprocess
import tempfile
from collections.abc import Iterable
from pathlib import Path

import numpy as np
from matplotlib.animation import FFMpegWriter, writers
from PIL import Image

ANIMATION_WRITERS = {".gif": "pillow", ".mp4": "ffmpeg"}
"""File suffix -> the movie writer of an animation (ffmpeg must be installed for MP4)."""


def movie_writer(path: Path) -> str:
    """The writer of path's suffix; refuses other suffixes, and an MP4 where matplotlib finds no ffmpeg."""
    name = ANIMATION_WRITERS.get(path.suffix.lower())
    if name is None:
        raise ValueError(f"path {path}: an animation is a .gif or an .mp4 file")
    if name == "ffmpeg" and not writers.is_available(name):
        raise ValueError(f"path {path}: an MP4 needs ffmpeg, which matplotlib does not find; write a .gif instead")
    return name


def write_gif(path: Path, frames: Iterable[np.ndarray], fps: float) -> None:
    """A looping GIF of (h, w, 4) opaque RGBA frames with one palette, Pillow's adaptive palette of the first frame.

    Every colour drawn is in the first frame (the moving artists are all there), and the later frames take the
    nearest of its colours. An adaptive palette per frame, as matplotlib's PillowWriter makes, cost about 40 ms a
    frame (median cut), twice what the drawing costs; the nearest-colour mapping costs about 1 ms.
    """
    images: list[Image.Image] = []
    for frame in frames:
        rgb = Image.fromarray(frame[..., :3])
        if images:
            images.append(rgb.quantize(palette=images[0], dither=Image.Dither.NONE))
        else:
            images.append(rgb.convert("P", palette=Image.Palette.ADAPTIVE))
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)


def write_mp4(path: Path, frames: Iterable[np.ndarray], fps: float, size: tuple[int, int]) -> None:
    """An H.264 MP4 of (h, w, 4) RGBA frames piped to ffmpeg, with matplotlib's FFMpegWriter's arguments."""
    width, height = size
    command = [FFMpegWriter.bin_path(), "-f", "rawvideo", "-vcodec", "rawvideo", "-s", f"{width}x{height}",
               "-pix_fmt", "rgba", "-framerate", str(fps), "-loglevel", "error", "-i", "pipe:",
               "-vcodec", "h264", "-pix_fmt", "yuv420p", "-y", str(path)]
    # stderr to a file, not a pipe: a pipe that nobody reads while frames are written could fill and block ffmpeg
    with tempfile.TemporaryFile() as log:
        proc = subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=log)
        try:
            for frame in frames:
                proc.stdin.write(np.ascontiguousarray(frame).tobytes())
        except BrokenPipeError:
            pass  # ffmpeg stopped early; its exit status and message say why
        finally:
            proc.stdin.close()
            proc.wait()
        if proc.returncode:
            log.seek(0)
            raise RuntimeError(f"path {path}: ffmpeg failed (exit {proc.returncode}): "
                               f"{log.read().decode(errors='replace').strip()}")


def write_movie(path: Path, writer: str, frames: Iterable[np.ndarray], fps: float, size: tuple[int, int]) -> None:
    """Write ``frames`` ((h, w, 4) RGBA of ``size`` (w, h) pixels) with ``writer`` (:func:`movie_writer`)."""
    if writer == "pillow":
        write_gif(path, frames, fps)
    else:
        write_mp4(path, frames, fps, size)
