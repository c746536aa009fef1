"""Frame annotations with Pillow: the simulated time and the colour scale."""
import numpy as np
from PIL import Image, ImageDraw, ImageFont

from .colors import KIND_RGB, UNITS, viridis
from .view import PANEL, TOP


def _font(size):
    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1
        return ImageFont.load_default()


def _fmt(v):
    a = abs(v)
    if a != 0 and (a >= 1e5 or a < 1e-2):
        return f"{v:.3g}"
    return f"{v:.4g}"


def nice_ticks(lo: float, hi: float, most: int = 6):
    """Evenly spaced round values (step 1, 2 or 5 x 10^k) in [lo, hi], at least 3 and at most
    ``most`` of them (Heckbert, "Nice numbers for graph labels", Graphics Gems, 1990)."""
    span = hi - lo
    if not np.isfinite(span) or span <= 0:
        return [lo]
    for step in sorted(m * 10.0 ** e for e in range(int(np.floor(np.log10(span))) - 2,
                                                   int(np.floor(np.log10(span))) + 1) for m in (1, 2, 5)):
        first = np.ceil(lo / step - 1e-9) * step
        ticks = [first + k * step for k in range(int(np.floor((hi - first) / step + 1e-9)) + 1)]
        if 3 <= len(ticks) <= most:
            return [0.0 if abs(t) < 1e-9 * step else float(t) for t in ticks]
    return [lo, hi]


def annotate(img: np.ndarray, t: float, title: str, field: str, vrange) -> np.ndarray:
    h, w, _ = img.shape
    im = Image.fromarray(img)
    d = ImageDraw.Draw(im)
    big, small = _font(max(14, h // 32)), _font(max(11, h // 48))
    d.text((12, 8), f"t = {t:.3f} s", fill=(20, 20, 20), font=big)
    d.text((w - PANEL - 12, 10), title, fill=(90, 90, 90), font=small, anchor="ra")
    x0 = w - PANEL + 28
    y0, y1 = TOP + 20, h - 40
    if field == "kind":
        for k, (name, col) in enumerate(zip(("fluid", "wall", "dummy"), KIND_RGB.values())):
            y = y0 + 30 * k
            d.rectangle([x0, y, x0 + 18, y + 18], fill=tuple(int(255 * c) for c in col))
            d.text((x0 + 26, y + 2), name, fill=(20, 20, 20), font=small)
        return np.asarray(im)
    bar = viridis(np.linspace(1, 0, y1 - y0))
    strip = (np.repeat(bar[:, None, :], 22, axis=1) * 255).astype(np.uint8)
    im.paste(Image.fromarray(strip), (x0, y0))
    d.rectangle([x0, y0, x0 + 21, y1 - 1], outline=(60, 60, 60))
    unit = UNITS.get(field, "")
    d.text((x0, y0 - 18), field.replace("_", " ") + (f" [{unit}]" if unit else ""), fill=(20, 20, 20), font=small)
    lo, hi = float(vrange[0]), float(vrange[1])
    span = (hi - lo) or 1.0
    for v in nice_ticks(lo, hi):
        y = int(round(y1 - 1 - (v - lo) / span * (y1 - 1 - y0)))
        d.line([x0 + 22, y, x0 + 27, y], fill=(60, 60, 60))
        d.text((x0 + 30, y), _fmt(v), fill=(20, 20, 20), font=small, anchor="lm")
    return np.asarray(im)
