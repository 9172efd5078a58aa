"""Top-view pictures of the scenario, drawn with numpy alone (no plotting library)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

_BACKGROUND = (246, 246, 242)
_BOX = (222, 233, 248)
_BOX_EDGE = (120, 150, 200)
_GROUND = (226, 241, 222)
_GROUND_EDGE = (130, 175, 120)
_IRS = (60, 60, 60)
_USER = (30, 150, 50)
_EAVES = (205, 40, 40)
_UAV_LOW = (40, 70, 200)
_UAV_HIGH = (150, 200, 255)


def positions_from_state(state: np.ndarray, scenario: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """Physical positions (m) from a normalised state vector (the inverse of docs/model.md §7's
    normalisation, exact to float32 precision): ``uavs`` ``[N, 3]``, ``user`` ``[3]`` and
    ``eavesdroppers`` ``[E, 3]`` (ground nodes at z = 0)."""
    s = np.asarray(state, dtype=np.float64)
    u, g = scenario["uav"], scenario["ground"]
    n = int(u["count"])
    e = len(g["eavesdroppers"])
    # With observation.velocity the state carries 3 N velocity values after the positions.
    velocity = 3 * n if scenario.get("observation", {}).get("velocity", False) else 0
    dim = 3 * n + 2 + 2 * e + velocity
    if s.shape != (dim,):
        raise ValueError(f"state has shape {s.shape}, expected ({dim},)")

    def back(v: np.ndarray, lo: float, hi: float) -> np.ndarray:
        return lo + (v + 1.0) * 0.5 * (hi - lo)

    uav = s[: 3 * n].reshape(n, 3)
    uavs = np.stack(
        [
            back(uav[:, 0], u["area_min"], u["area_max"]),
            back(uav[:, 1], u["area_min"], u["area_max"]),
            back(uav[:, 2], u["h_min"], u["h_max"]),
        ],
        axis=1,
    )
    ground = s[3 * n : 3 * n + 2 + 2 * e].reshape(1 + e, 2)
    xy = np.stack(
        [back(ground[:, 0], g["x_min"], g["x_max"]), back(ground[:, 1], g["y_min"], g["y_max"])],
        axis=1,
    )
    nodes = np.concatenate([xy, np.zeros((1 + e, 1))], axis=1)
    return {"uavs": uavs, "user": nodes[0], "eavesdroppers": nodes[1:]}


class _Canvas:
    def __init__(self, scenario: Mapping[str, Any], width: int):
        u, g, irs = scenario["uav"], scenario["ground"], scenario["irs"]
        xs = [u["area_min"], u["area_max"], g["x_min"], g["x_max"], irs["position"][0]]
        ys = [u["area_min"], u["area_max"], g["y_min"], g["y_max"], irs["position"][1]]
        margin = 0.04 * max(max(xs) - min(xs), max(ys) - min(ys))
        self.x0, self.x1 = min(xs) - margin, max(xs) + margin
        self.y0, self.y1 = min(ys) - margin, max(ys) + margin
        self.scale = width / (self.x1 - self.x0)
        height = max(16, int(round((self.y1 - self.y0) * self.scale)))
        self.img = np.empty((height, width, 3), dtype=np.uint8)
        self.img[:] = _BACKGROUND

    def px(self, x: float, y: float) -> tuple[float, float]:
        """World (x, y) → (column, row); north (+y) is up."""
        return (x - self.x0) * self.scale, (self.y1 - y) * self.scale

    def rect(self, x0: float, y0: float, x1: float, y1: float, fill, edge=None) -> None:
        c0, r1 = self.px(x0, y0)
        c1, r0 = self.px(x1, y1)
        h, w = self.img.shape[:2]
        r0, r1 = int(max(0, np.floor(r0))), int(min(h, np.ceil(r1)))
        c0, c1 = int(max(0, np.floor(c0))), int(min(w, np.ceil(c1)))
        self.img[r0:r1, c0:c1] = fill
        if edge is not None and r1 > r0 and c1 > c0:
            self.img[r0, c0:c1] = edge
            self.img[r1 - 1, c0:c1] = edge
            self.img[r0:r1, c0] = edge
            self.img[r0:r1, c1 - 1] = edge

    def disk(self, x: float, y: float, radius: float, fill, ring=None) -> None:
        cx, cy = self.px(x, y)
        h, w = self.img.shape[:2]
        r = radius + 1.5
        rows = np.arange(max(0, int(cy - r)), min(h, int(cy + r) + 1))
        cols = np.arange(max(0, int(cx - r)), min(w, int(cx + r) + 1))
        if rows.size == 0 or cols.size == 0:
            return
        d2 = (rows[:, None] + 0.5 - cy) ** 2 + (cols[None, :] + 0.5 - cx) ** 2
        patch = self.img[rows[0] : rows[-1] + 1, cols[0] : cols[-1] + 1]
        if ring is not None:
            patch[d2 <= (radius + 1.2) ** 2] = ring
        patch[d2 <= radius**2] = fill

    def cross(self, x: float, y: float, radius: float, colour) -> None:
        cx, cy = self.px(x, y)
        h, w = self.img.shape[:2]
        for t in np.linspace(-radius, radius, int(4 * radius) + 1):
            for dx, dy in ((t, t), (t, -t)):
                c, r = int(cx + dx), int(cy + dy)
                if 0 <= r < h and 0 <= c < w:
                    self.img[r, c] = colour


def render_state(
    state: np.ndarray,
    scenario: Mapping[str, Any],
    weights: Sequence[float] | np.ndarray | None = None,
    width: int = 480,
) -> np.ndarray:
    """A top view (north up) of one state as an RGB ``uint8`` array ``[H, W, 3]``.

    The flyable box is blue, the ground region green; the IRS is the dark bar, the user the
    green disk, eavesdroppers red crosses. UAVs are blue disks, lighter the higher they fly,
    with a dark ring whose presence marks a radiating UAV (excitation weight ``I > 0.05`` when
    ``weights`` are given).
    """
    pos = positions_from_state(state, scenario)
    u, g, irs = scenario["uav"], scenario["ground"], scenario["irs"]
    cv = _Canvas(scenario, int(width))
    cv.rect(g["x_min"], g["y_min"], g["x_max"], g["y_max"], _GROUND, _GROUND_EDGE)
    cv.rect(u["area_min"], u["area_min"], u["area_max"], u["area_max"], _BOX, _BOX_EDGE)
    # The IRS lies in the x = const plane with its columns along y: draw it as a bar, at least
    # a few pixels long so that it stays visible.
    ix, iy = irs["position"][0], irs["position"][1]
    wavelength = 299_792_458.0 / scenario["radio"]["carrier_hz"]
    half = max(3.0 / cv.scale, 0.5 * irs["cols"] * irs["spacing_wavelengths"] * wavelength)
    thick = 1.5 / cv.scale
    cv.rect(ix - thick, iy - half, ix + thick, iy + half, _IRS)
    unit = max(3.0, cv.scale * 1.6)
    cv.disk(pos["user"][0], pos["user"][1], unit * 1.3, _USER)
    for e in pos["eavesdroppers"]:
        cv.cross(e[0], e[1], unit * 1.3, _EAVES)
    lo, hi = u["h_min"], u["h_max"]
    w = None if weights is None else np.asarray(weights, dtype=np.float64).reshape(-1)
    for m, p in enumerate(pos["uavs"]):
        t = float(np.clip((p[2] - lo) / (hi - lo), 0.0, 1.0))
        colour = tuple(int(a + t * (b - a)) for a, b in zip(_UAV_LOW, _UAV_HIGH))
        radiating = w is None or (m < w.size and w[m] > 0.05)
        cv.disk(p[0], p[1], unit, colour, ring=(20, 20, 60) if radiating else None)
    return cv.img


def write_png(path: str, image: np.ndarray) -> None:
    """Save an RGB ``uint8`` image as PNG with the standard library alone."""
    import struct
    import zlib

    img = np.ascontiguousarray(image, dtype=np.uint8)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"expected an [H, W, 3] image, got shape {img.shape}")
    h, w = img.shape[:2]
    raw = b"".join(b"\x00" + img[r].tobytes() for r in range(h))

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    png = b"\x89PNG\r\n\x1a\n"
    png += chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
    png += chunk(b"IDAT", zlib.compress(raw, 6))
    png += chunk(b"IEND", b"")
    with open(path, "wb") as f:
        f.write(png)
