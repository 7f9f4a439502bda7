"""Text and picture frames of a :class:`~shieldgame.arenas.GridArena`.

* :func:`ansi_frame`: the map as text with the agent as ``A``; a closed gate is
  ``D``, an open gate ``d``; a timed hazard is ``X`` while active and shows its
  symbol while free; a header gives the time step and the gates, a footer a
  line per timed symbol (its schedule, hazard or free now) and the proposed
  and applied actions.
* :func:`rgb_frame`: a uint8 RGB picture, ``cell_px`` pixels a cell: free cells
  light grey, start cells blue, goal green, hazards red, closed gates purple
  with bars, open gates pale yellow, walls dark, cells of a declared label
  symbol pale green with the symbol written on them, timed hazards red while
  active and pale pink while free (their symbol written on them), the agent a
  dark disc.
* :func:`overlay_actions`: draws the proposed (orange, wide) and applied
  (purple, narrow) actions as arrows from the agent's cell on any frame; a
  ``stop`` is a ring around the agent.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from PIL import Image, ImageDraw

from shieldgame.arenas.base import ACTION_NAMES, MOVES, integer

# ``arena`` below is a GridArena (rows, cols, layout, hazards(t), gate_open,
# cell_px); typed ``Any`` because the grid module imports this one.
GridArena = Any

__all__ = ["COLORS", "ARROWS", "ansi_frame", "rgb_frame", "overlay_actions"]

COLORS: dict[str, tuple[int, int, int]] = {
    "free": (238, 238, 238),
    "start": (150, 190, 250),
    "goal": (60, 175, 75),
    "hazard": (215, 40, 40),
    "gate_closed": (125, 35, 140),
    "gate_open": (250, 225, 140),
    "wall": (45, 45, 55),
    "label": (200, 225, 215),
    "timed_free": (245, 205, 205),
    "grid": (190, 190, 190),
    "agent": (20, 30, 110),
    "agent_edge": (255, 255, 255),
    "proposed": (255, 140, 0),
    "applied": (110, 0, 170),
}

#: glyph of each action for text output
ARROWS: tuple[str, ...] = ("↑", "↓", "←", "→", "·")


def _action_name(a: int | None) -> str:
    return "-" if a is None else f"{ACTION_NAMES[a]} {ARROWS[a]}"


def _check_action(arena: GridArena, a: int | None, what: str) -> int | None:
    if a is None:
        return None
    v = integer(a, what)
    if not 0 <= v < arena.n_actions:
        raise ValueError(f"{what} must be in 0..{arena.n_actions - 1} or None, got {v}")
    return v


def ansi_frame(
    arena: GridArena, state: int | None, t: int, *, proposed: int | None = None, applied: int | None = None
) -> str:
    """The map at time ``t`` as text, the agent (``A``) in ``state``."""
    proposed = _check_action(arena, proposed, "proposed action")
    applied = _check_action(arena, applied, "applied action")
    hazards = arena.hazards(t)
    chars = list(arena.layout.flat)
    for cell in arena.gate_open:
        chars[cell] = "D" if hazards[cell] else "d"
    for cell, sym in enumerate(arena.layout.flat):
        if sym in arena.layout.timed and hazards[cell]:
            chars[cell] = "X"
    if state is not None:
        chars[state] = "A"
    cols = arena.cols
    grid = ["".join(chars[r * cols : (r + 1) * cols]) for r in range(arena.rows)]
    head = f"{arena.name}" + (f" [{arena.phase}]" if arena.phase else "") + f"  t={t}"
    if state is not None:
        head += f"  agent={state} {arena.rowcol(state)}"
        if hazards[state]:
            head += "  COLLISION"
    lines = [head]
    for cell, open_t in arena.gate_open.items():
        status = "closed" if hazards[cell] else "open"
        lines.append(f"gate {cell} {arena.rowcol(cell)}: {status} (open from t={open_t})")
    lines.extend(grid)
    lines.extend(_timed_lines(arena, hazards))
    if proposed is not None or applied is not None:
        lines.append(f"proposed: {_action_name(proposed)}  applied: {_action_name(applied)}")
    return "\n".join(lines) + "\n"


def _timed_lines(arena: GridArena, hazards: np.ndarray) -> list[str]:
    """A line per timed symbol, after the grid (the rows above it are the head and the gates)."""
    flat = arena.layout.flat
    return [
        f"timed {sym} ({schedule.text()}): {'hazard' if hazards[flat.index(sym)] else 'free'}"
        for sym, schedule in arena.layout.timed.items()
    ]


def rgb_frame(
    arena: GridArena, state: int | None, t: int, *, proposed: int | None = None, applied: int | None = None
) -> np.ndarray:
    """uint8 (rows*cell_px, cols*cell_px, 3) picture of the arena at time ``t``."""
    proposed = _check_action(arena, proposed, "proposed action")
    applied = _check_action(arena, applied, "applied action")
    px = arena.cell_px
    hazards = arena.hazards(t)
    flat = arena.layout.flat
    palette = {".": "free", "S": "start", "G": "goal", "X": "hazard", "#": "wall"}
    img = Image.new("RGB", (arena.cols * px, arena.rows * px), COLORS["free"])
    draw = ImageDraw.Draw(img)
    for cell, sym in enumerate(flat):
        r, c = divmod(cell, arena.cols)
        box = (c * px, r * px, (c + 1) * px - 1, (r + 1) * px - 1)
        if sym == "D":
            closed = bool(hazards[cell])
            draw.rectangle(box, fill=COLORS["gate_closed" if closed else "gate_open"])
            if closed:  # bars make the closed gate readable without colour
                for k in range(1, 4):
                    y = r * px + k * px // 4
                    draw.line((c * px + 2, y, (c + 1) * px - 3, y), fill=COLORS["wall"], width=max(1, px // 16))
        elif sym in palette:
            draw.rectangle(box, fill=COLORS[palette[sym]])
        else:  # a timed hazard (red while active) or a label symbol of the map's @labels, marked by its symbol
            timed = sym in arena.layout.timed
            fill = ("hazard" if hazards[cell] else "timed_free") if timed else "label"
            draw.rectangle(box, fill=COLORS[fill])
            draw.text((c * px + px // 3, r * px + px // 4), sym, fill=COLORS["wall"])
        draw.rectangle(box, outline=COLORS["grid"])
    if state is not None:
        r, c = divmod(state, arena.cols)
        m = max(2, px // 5)
        draw.ellipse(
            (c * px + m, r * px + m, (c + 1) * px - 1 - m, (r + 1) * px - 1 - m),
            fill=COLORS["agent"],
            outline=COLORS["agent_edge"],
            width=max(1, px // 16),
        )
    frame = np.asarray(img, dtype=np.uint8).copy()
    if state is not None and (proposed is not None or applied is not None):
        frame = overlay_actions(frame, state, proposed=proposed, applied=applied, cols=arena.cols, cell_px=px)
    return frame


def overlay_actions(
    frame: np.ndarray,
    state: int,
    *,
    proposed: int | None = None,
    applied: int | None = None,
    cols: int,
    cell_px: int = 32,
) -> np.ndarray:
    """A copy of ``frame`` with arrows for the proposed and applied actions at ``state``.

    ``cols`` is the grid width in cells, ``cell_px`` the pixel size of a cell.
    When both are given they are drawn side by side, so equal actions stay visible.
    """
    arr = np.asarray(frame)
    if arr.ndim != 3 or arr.shape[2] != 3 or arr.dtype != np.uint8:
        raise ValueError(f"frame must be a uint8 (H, W, 3) array, got {arr.dtype} {arr.shape}")
    img = Image.fromarray(arr.copy())
    draw = ImageDraw.Draw(img)
    r, c = divmod(int(state), cols)
    cx, cy = c * cell_px + cell_px / 2, r * cell_px + cell_px / 2
    both = proposed is not None and applied is not None
    for which, a, width, side in (
        ("proposed", proposed, max(2, cell_px // 8), -1),
        ("applied", applied, max(1, cell_px // 14), 1),
    ):
        if a is None:
            continue
        if not 0 <= a < len(MOVES):
            raise ValueError(f"{which} action must be in 0..{len(MOVES) - 1} or None, got {a}")
        dr, dc = MOVES[a]
        color = COLORS[which]
        if dr == dc == 0:  # stop: a ring, the proposed one outside
            rad = cell_px * (0.47 if which == "proposed" else 0.40)
            draw.ellipse((cx - rad, cy - rad, cx + rad, cy + rad), outline=color, width=width)
            continue
        off = side * cell_px * 0.1 if both else 0.0
        ox, oy = -dr * off, dc * off  # perpendicular offset
        length = cell_px * 0.85
        x0, y0 = cx + ox + dc * cell_px * 0.2, cy + oy + dr * cell_px * 0.2
        x1, y1 = cx + ox + dc * length, cy + oy + dr * length
        draw.line((x0, y0, x1, y1), fill=color, width=width)
        head = cell_px * 0.2
        px_, py_ = -dr, dc  # unit perpendicular
        tip = (x1 + dc * head * 0.6, y1 + dr * head * 0.6)
        draw.polygon(
            [tip, (x1 + px_ * head * 0.6, y1 + py_ * head * 0.6), (x1 - px_ * head * 0.6, y1 - py_ * head * 0.6)],
            fill=color,
        )
    return np.asarray(img, dtype=np.uint8).copy()
