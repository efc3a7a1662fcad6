"""Frames of a mission: an RGB image and a text view (what :class:`~envs.threat_search.ThreatSearchEnv` renders).

The functions take the mission and the drawing options, not the environment, so that this module
does not depend on it.
"""

from __future__ import annotations

import math
from typing import TypeAlias

import numpy as np
import numpy.typing as npt

from swarm.world import Mission

Frame: TypeAlias = npt.NDArray[np.uint8]
"""An ``(H, W, 3)`` RGB image."""

_DRONE_COLOURS = [(31, 119, 180), (44, 160, 44), (255, 127, 14), (148, 103, 189), (140, 86, 75), (227, 119, 194)]


def render_rgb(mission: Mission, drone: int = 0, pixels: int = 480, comm_radius: float | None = None) -> Frame:
    """``(H, W, 3)`` uint8: drone ``drone``'s map (white = no target, black = target), every
    drone with its sensing circle, the links between drones within ``comm_radius`` (None: no
    links), and each target (a red cross; green once found)."""
    from PIL import Image, ImageDraw

    params = mission.params
    b = params.b
    scale = max(1, pixels // b)
    grey = (255.0 * (1.0 - mission.drones[drone].threat_map.p)).astype(np.uint8)
    # the map is indexed [x, y]; images are [row, col] with y growing upwards
    image = Image.fromarray(np.flipud(grey.T)).convert("RGB").resize((b * scale, b * scale), Image.Resampling.NEAREST)
    draw = ImageDraw.Draw(image)

    def centre(cell: tuple[int, int]) -> tuple[float, float]:
        return (cell[0] + 0.5) * scale, (b - cell[1] - 0.5) * scale

    positions = [d.position for d in mission.drones]
    if comm_radius is not None:
        for i, p in enumerate(positions):
            for q in positions[i + 1 :]:
                if params.R0 * math.dist(p, q) <= comm_radius:
                    draw.line([centre(p), centre(q)], fill=(230, 190, 0), width=max(1, scale // 2))
    radius = params.sensing_radius / params.R0 * scale
    for i, p in enumerate(positions):
        colour = _DRONE_COLOURS[i % len(_DRONE_COLOURS)]
        cx, cy = centre(p)
        draw.ellipse([cx - radius, cy - radius, cx + radius, cy + radius], outline=(0, 190, 190), width=1)
        dot = max(2.0, 1.2 * scale)
        draw.ellipse([cx - dot, cy - dot, cx + dot, cy + dot], fill=colour, outline=(0, 0, 0) if i == drone else colour)
    arm = max(3.0, 1.5 * scale)
    for cell, found in zip(mission.targets, mission.found):
        tx, ty = centre(cell)
        colour = (220, 20, 20) if found is None else (20, 160, 60)
        draw.line([(tx - arm, ty - arm), (tx + arm, ty + arm)], fill=colour, width=2)
        draw.line([(tx - arm, ty + arm), (tx + arm, ty - arm)], fill=colour, width=2)
    return np.asarray(image, dtype=np.uint8)


def render_ansi(mission: Mission, drone: int = 0, width: int = 50) -> str:
    """A text view: one line per drone, then drone ``drone``'s map on a coarse character grid (``T`` a target,
    ``t`` one found)."""
    b = mission.params.b
    targets = mission.targets
    found = sum(time is not None for time in mission.found)
    where = f"target {targets[0]}" if len(targets) == 1 else f"targets {targets}  found {found}"
    lines = [f"t = {mission.time:.1f}  {where}  declared {mission.declaration is not None}"]
    for i, d in enumerate(mission.drones):
        lines.append(f"drone_{i} at {d.position}  max P {d.threat_map.max_probability():.3f}  scans {d.log.scans}")
    step = max(1, math.ceil(b / width))
    shades = " .:-=+*#%@"
    p = mission.drones[drone].threat_map.p
    drones = {d.position: str(i % 10) for i, d in enumerate(mission.drones)}
    # a target still sought shows over one found in the same block (or cell: moving targets may share one)
    marks = {cell: "T" for cell, time in zip(targets, mission.found) if time is None}
    for cell in targets:
        marks.setdefault(cell, "t")
    for y in range(b - 1, -1, -step):
        row = []
        for x in range(0, b, step):
            block = p[x : x + step, max(y - step + 1, 0) : y + 1]
            mark = _mark(drones, x, y, step) or _mark(marks, x, y, step)
            row.append(mark or shades[min(int(block.max() * len(shades)), len(shades) - 1)])
        lines.append("".join(row))
    return "\n".join(lines)


def _mark(marks: dict[tuple[int, int], str], x: int, y: int, step: int) -> str | None:
    """The first of ``marks`` in the block of ``step x step`` cells from column ``x`` down from row ``y``."""
    return next((c for (cx, cy), c in marks.items() if x <= cx < x + step and y - step < cy <= y), None)
