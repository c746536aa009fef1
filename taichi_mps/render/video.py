"""Frames to video with imageio-ffmpeg (its own ffmpeg binary: no system ffmpeg needed)."""
import os

import imageio.v2 as imageio
import numpy as np

from ..errors import RenderError


class EncodeError(RenderError):
    """The video encoder failed (a broken or missing ffmpeg, an unreadable frame)."""


def write_png(path, img):
    os.makedirs(os.path.dirname(path), exist_ok=True)
    # hidden, and ending in .png for imageio: never taken for a frame if left by a kill
    tmp = os.path.join(os.path.dirname(path), "." + os.path.basename(path) + ".tmp.png")
    imageio.imwrite(tmp, img)
    os.replace(tmp, path)


def frame_files(folder):
    if not os.path.isdir(folder):
        return []
    return sorted(os.path.join(folder, f) for f in os.listdir(folder) if f.startswith("frame_") and f.endswith(".png"))


def encode(frames, path, fps=30):
    """H.264 / yuv420p mp4 (or GIF by extension) of the PNG files ``frames``, size kept."""
    if not frames:
        return None
    tmp = path + ".part" + os.path.splitext(path)[1]
    try:
        try:
            _encode(frames, tmp, fps)
        except MemoryError:
            raise
        except Exception as exc:  # stops (KeyboardInterrupt, signals) are BaseExceptions
            raise EncodeError(f"{path}: the video encoder failed ({type(exc).__name__}: "
                              f"{str(exc).strip().splitlines()[-1] if str(exc).strip() else 'no message'})") from None
    except BaseException:
        # a failing encoder or a stop leaves no half-written video beside the old one
        if os.path.exists(tmp):
            os.remove(tmp)
        raise
    os.replace(tmp, path)
    return path


def _encode(frames, tmp, fps):
    if tmp.endswith(".gif"):
        with imageio.get_writer(tmp, mode="I", duration=1.0 / fps, loop=0) as w:
            for f in frames:
                w.append_data(imageio.imread(f))
    else:
        # macro_block_size=1 keeps the frame size (imageio would otherwise resize to x16)
        with imageio.get_writer(tmp, fps=fps, codec="libx264", pixelformat="yuv420p",
                                macro_block_size=1, quality=8, ffmpeg_log_level="error") as w:
            for f in frames:
                img = imageio.imread(f)[..., :3]
                h, wd = img.shape[:2]
                if h % 2 or wd % 2:  # yuv420p needs even sides
                    img = np.pad(img, ((0, h % 2), (0, wd % 2), (0, 0)), mode="edge")
                w.append_data(img)
