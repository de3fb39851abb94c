"""Scripted teachers on the encoded grid, for behaviour cloning (``bc:`` in a config).

Everything is computed from what the Python side has: the batch of encoded
observations [K, 4, 30, 30] (docs/design.md#5-sensor-encoding: channels
undetected landmark, agent, obstacle/wall, detected landmark; row 0 farthest
ahead, column 0 leftmost, 1 m cells). The grid size, the channel indices, the
cell size and the cells' centres are the encoder's own, from the bindings
(``lcx_env.GRID``, ``lcx_env.CH_*``, ``lcx_env.CELL_SIZE_M``,
``lcx_env.cell_centres()``, all ``lcx_proto::sensor``). Body frame: x
forward, y left; the centre of cell (row, col) is (14.5 - row, 14.5 - col).
Actions are [forward, right, rotate] in [-1, 1] (right > 0 moves to the
robot's right, rotate > 0 counter-clockwise) and the observe flag.

Four teachers, all memoryless (a function of the grid alone, so a feed-forward
actor can fit them):

- ``greedy``: ``agent/src/policy.rs`` ``GreedyPolicy`` as closely as the grid
  allows. Move straight at the nearest undetected landmark and turn to face
  it; with none on the grid go straight ahead, turning on the spot while an
  obstacle blocks the way (GreedyPolicy's random wander turns need its RNG
  and its memory; this teacher drops them and always turns to the freer side).
  Obstacle cells within 4 m push it away. Observe when an undetected landmark
  is in line of sight, approximated on the grid: an undetected-landmark cell
  with no obstacle cell on the straight line from the agent (the grid centre)
  to the cell's centre.
- ``greedy_plus``: the same motion, two changes. It goes for the nearest
  undetected landmark *in line of sight* first (one behind an obstacle only
  when none is in sight, where GreedyPolicy can stay pinned against the
  obstacle), and it also observes when a landmark, known or not, is in sight
  in the cell 14.5 m straight ahead (``TRIGGER_CELLS``). GreedyPolicy
  observes only when something new is in sight, so once its surroundings are
  known it stops observing and never reaches the evaluation's 1500
  observations (docs/results.md: 925 after 2.5 M ticks); these extra
  observations of known landmarks from new places keep the count going
  (about one per 200 decisions per agent) and add 1- and 2-simplices.
- ``frugal`` (for the GridSensor layout, the paper preset): greedy_plus's motion, a thriftier observe rule. Every
  observation counts against the budget, and on the paper preset a robot moves ~3 m per decision, so
  greedy_plus's "an undetected landmark is on the grid" fires almost every decision (and for landmarks up to
  21 m away, which cannot be observed) and spends the budget a landmark at a time. frugal observes when at least
  ``FRUGAL_MIN_CELLS`` (6) undetected-landmark cells within 15 m are in sight (a GridSensor landmark fills 4-9
  cells: about one landmark, more often two), or when a landmark, known or not, is in sight 14-15 m ahead within
  +-10 degrees (which keeps the count going once little is new). Chosen in the training env on 4 maps with 10
  obstacles (docs/training.md section 8): 123 / 297 / 550 / 851 0-simplices at 100 / 250 / 500 / 1000
  observations against greedy_plus's 91 / 223 / 429 / 797.
- ``dense`` (the paper preset): an observe rule that waits for views with much that is new, and
  greedy_plus's motion without its chase of landmarks out of sight. It observes when at least
  ``DENSE_MIN_CELLS`` (40) undetected-landmark cells within 15 m are in sight (5-10 landmarks), or when an
  undetected landmark is in sight within ``DENSE_ARRIVE_M`` (3 m), so that a robot that went for a landmark does
  observe it (without this it circles landmarks it never observes), or, with no undetected landmark in sight
  within 15 m, on frugal's ring ahead (the count goes on in known country). It drives at the nearest undetected
  landmark in sight; with none in sight it goes straight, turning to the freer side at obstacles, instead of
  heading for one behind an obstacle (where a clone stayed pinned against the obstacle for the rest of the run,
  tens of thousands of contacts, in 2 of 10 lcx bench runs). In the training env with every landmark to find
  (8 maps, 10 obstacles, seed 2): 286 / 597 / 839 / 968 / 984 0-simplices at 100 / 250 / 500 / 1000 / 1500
  observations, 1500 in 2,714 decisions (docs/training.md section 11).
"""

from __future__ import annotations

import numpy as np

from lcx_env import CELL_SIZE_M, CH_DETECTED, CH_OBSTACLE, CH_UNDETECTED, GRID, cell_centres

TEACHERS = ("greedy", "greedy_plus", "frugal", "dense")

_CENTRES = cell_centres()  # [GRID * GRID, 2] float32, row-major
CELL_X = np.ascontiguousarray(_CENTRES[:, 0])  # forward, m
CELL_Y = np.ascontiguousarray(_CENTRES[:, 1])  # left, m
CELL_D2 = CELL_X**2 + CELL_Y**2
SENSOR_RANGE_M = 15.0  # landmarks farther than this are on a GridSensor grid but cannot be observed


def _cell_of(x, y):
    """The cell holding body-frame point (x, y), as the encoder fills a landmark's cell: floor(GRID / 2 - x / cell size)."""
    row = np.clip(np.floor(GRID / 2 - x / CELL_SIZE_M), 0, GRID - 1).astype(np.int64)
    col = np.clip(np.floor(GRID / 2 - y / CELL_SIZE_M), 0, GRID - 1).astype(np.int64)
    return row * GRID + col


def _segment_cells(step=0.1, start=0.5):
    """[GRID^2, L] int: the cells on the segment from the agent to the centre of cell t (t excluded), padded with GRID^2."""
    n = GRID * GRID
    lists = []
    for t in range(n):
        d = float(np.sqrt(CELL_D2[t]))
        if d <= start:
            lists.append(np.zeros(0, np.int64))
            continue
        r = np.arange(start, d, step, dtype=np.float32) / d
        cells = np.unique(_cell_of(r * CELL_X[t], r * CELL_Y[t]))
        lists.append(cells[cells != t])
    width = max(len(c) for c in lists)
    out = np.full((n, width), n, np.int64)
    for t, c in enumerate(lists):
        out[t, : len(c)] = c
    return out


_SEGMENTS = None


def segments():
    global _SEGMENTS
    if _SEGMENTS is None:
        _SEGMENTS = _segment_cells()
    return _SEGMENTS


def occluded(obs):
    """[K, GRID^2] bool: cells with an obstacle cell on the segment from the agent to their centre."""
    obs = np.asarray(obs)
    k = obs.shape[0]
    obst = np.zeros((k, GRID * GRID + 1), bool)  # one extra, always free, cell for the padding
    obst[:, :-1] = obs[:, CH_OBSTACLE].reshape(k, -1) > 0.5
    return obst[:, segments()].any(-1)  # [K, GRID^2 targets]


def in_sight(obs, blocked_cells=None):
    """[K, GRID^2] bool: undetected-landmark cells with no obstacle cell between them and the agent."""
    obs = np.asarray(obs)
    und = obs[:, CH_UNDETECTED].reshape(obs.shape[0], -1) > 0.5
    return und & ~(occluded(obs) if blocked_cells is None else blocked_cells)


def _nearest(mask):
    """Index of the nearest set cell per row (first in row-major order on ties, as the Rust loop), -1 if none."""
    d2 = np.where(mask, CELL_D2[None, :], np.inf)
    idx = np.argmin(d2, axis=1)
    return np.where(np.isfinite(d2[np.arange(len(idx)), idx]), idx, -1)


def _repulsion(obs, k):
    obst = obs[:, CH_OBSTACLE].reshape(k, -1) > 0.5
    near = obst & (CELL_D2[None, :] < 16.0)
    d = np.maximum(np.sqrt(CELL_D2), 0.3)
    w = near / (d**3)[None, :]
    rx = -(w * CELL_X[None, :]).sum(1)
    ry = -(w * CELL_Y[None, :]).sum(1)
    ahead = (CELL_X > 0) & (CELL_X < 4) & (np.abs(CELL_Y) < 2)
    blocked = (obst & ahead[None, :]).any(1)
    # the freer side: fewer obstacle cells to the left (y > 0) than to the right -> turn left (+1)
    left = (near & (CELL_Y > 0)[None, :]).sum(1)
    right = (near & (CELL_Y < 0)[None, :]).sum(1)
    turn = np.where(left <= right, 1.0, -1.0)
    return rx, ry, blocked, turn


# greedy_plus's extra observations: a landmark (detected or not) in sight in one of these cells
TRIGGER_CELLS = [(0, 15)]  # (row, col): 14.5 m ahead, just right of the heading


def padding_trigger(obs):
    """[K] bool: a landmark in line of sight in a TRIGGER_CELLS cell (GreedyPolicy alone stops observing once
    nothing new is in sight, and never reaches the evaluation's 1500 observations; these observations of known
    landmarks from new places add 1- and 2-simplices and keep the count going)."""
    obs = np.asarray(obs)
    lm = (obs[:, CH_UNDETECTED] > 0.5) | (obs[:, CH_DETECTED] > 0.5)
    free = ~occluded(obs)
    out = np.zeros(obs.shape[0], bool)
    for r, c in TRIGGER_CELLS:
        out |= lm[:, r, c] & free[:, r * GRID + c]
    return out


# frugal's rules: observe when at least FRUGAL_MIN_CELLS undetected-landmark cells within the 15 m observation
# range are in sight, or when a landmark (detected or not) is in sight on the ring FRUGAL_RING ahead
FRUGAL_MIN_CELLS = 6
FRUGAL_RING = (14.0, 15.0, 10.0)  # inner radius m, outer radius m, half angle deg


def _frugal_cells():
    d = np.sqrt(CELL_D2)
    ang = np.degrees(np.abs(np.arctan2(CELL_Y, CELL_X)))
    lo, hi, half = FRUGAL_RING
    return d <= SENSOR_RANGE_M, (d >= lo) & (d <= hi) & (ang <= half)


def _observe_inputs(obs, blocked_cells):
    """What frugal's and dense's rules read, per agent and cell [K, GRID^2]: undetected landmarks in sight
    within 15 m, and landmarks (detected or not) in sight on the ring ahead."""
    obs = np.asarray(obs)
    k = obs.shape[0]
    near, ring = _frugal_cells()
    free = ~(occluded(obs) if blocked_cells is None else blocked_cells)
    und = obs[:, CH_UNDETECTED].reshape(k, -1) > 0.5
    lm = und | (obs[:, CH_DETECTED].reshape(k, -1) > 0.5)
    return und & free & near[None, :], lm & free & ring[None, :]


def frugal_observe(obs, blocked_cells=None):
    """[K] bool: frugal's observe rule on an lcx-ordered grid (see the module doc)."""
    sight, ring = _observe_inputs(obs, blocked_cells)
    return (sight.sum(1) >= FRUGAL_MIN_CELLS) | ring.any(1)


# dense's rules (see the module doc)
DENSE_MIN_CELLS = 40
DENSE_ARRIVE_M = 3.0


def dense_observe(obs, blocked_cells=None):
    """[K] bool: dense's observe rule on an lcx-ordered grid (see the module doc)."""
    sight, ring = _observe_inputs(obs, blocked_cells)
    many = sight.sum(1) >= DENSE_MIN_CELLS
    arrived = (sight & (CELL_D2 <= DENSE_ARRIVE_M**2)[None, :]).any(1)
    pad = ring.any(1) & ~sight.any(1)
    return many | arrived | pad


def _heading(x, y):
    return np.clip(np.arctan2(y, x) / np.pi * 2.0, -1.0, 1.0)


def lcx_view(obs, encoder):
    """``obs`` [K, 4, 30, 30] seen in the ``lcx`` index order (row 0 ahead, column 0 left), whichever layout
    encoded it. A GridSensor cell (h, w) has its centre at (forward, left) = (w - 14.5, h - 14.5) and an lcx
    cell (row, col) at (14.5 - row, 14.5 - col): the same centres with w = 29 - row, h = 29 - col, so
    lcx[c, row, col] = gridsensor[c, 29 - col, 29 - row]. The shapes differ (a GridSensor landmark is a disk of
    several cells, walls are their inner face, nothing is cut at 15 m); the teacher's rules read both."""
    obs = np.asarray(obs, dtype=np.float32)
    if encoder == "lcx":
        return obs
    if encoder != "gridsensor":
        raise ValueError(f"unknown encoder {encoder!r} (lcx or gridsensor)")
    return np.ascontiguousarray(obs[:, :, ::-1, ::-1].transpose(0, 1, 3, 2))


def teacher_actions(obs, kind="greedy", observe_allowed=None, encoder="lcx", speed=1.0):
    """Teacher decisions for a batch: (cont [K, 3] float32 in [-1, 1], observe [K] bool). ``encoder`` names
    the layout of ``obs``; ``speed`` scales the forward and sideways command (``bc.teacher_speed``)."""
    if kind not in TEACHERS:
        raise ValueError(f"unknown teacher {kind!r} (one of {TEACHERS})")
    obs = lcx_view(obs, encoder)
    k = obs.shape[0]
    blocked_cells = occluded(obs)  # shared by the in-sight test and frugal's rule
    sight = in_sight(obs, blocked_cells)
    und = obs[:, CH_UNDETECTED].reshape(k, -1) > 0.5
    rx, ry, blocked, turn = _repulsion(obs, k)
    fwd = np.ones(k, np.float32)
    left = np.zeros(k, np.float32)
    rot = np.zeros(k, np.float32)
    if kind == "greedy":
        tgt = _nearest(und)
    elif kind == "dense":  # the nearest one in sight, or none (go straight)
        tgt = _nearest(sight)
    else:  # the nearest one in sight first: one behind an obstacle only when none is in sight
        tgt = np.where(sight.any(1), _nearest(sight), _nearest(und))
    has = tgt >= 0
    ti = np.maximum(tgt, 0)
    x, y = CELL_X[ti], CELL_Y[ti]
    d = np.maximum(np.sqrt(x * x + y * y), 1e-3)
    fwd = np.where(has, x / d, np.where(blocked, 0.0, 1.0))
    left = np.where(has, y / d, 0.0)
    rot = np.where(has, _heading(x, y), np.where(blocked, turn, 0.0))
    fwd = fwd + 2.0 * rx
    left = left + 2.0 * ry
    n = np.sqrt(fwd * fwd + left * left)
    scale = np.where(n > 1.0, 1.0 / np.maximum(n, 1e-9), 1.0)
    fwd, left = fwd * scale * speed, left * scale * speed
    cont = np.stack([fwd, -left, rot], 1).astype(np.float32)
    observe = sight.any(1)
    if kind == "greedy_plus":
        observe |= padding_trigger(obs)
    elif kind == "frugal":
        observe = frugal_observe(obs, blocked_cells)
    elif kind == "dense":
        observe = dense_observe(obs, blocked_cells)
    if observe_allowed is not None:
        observe &= np.asarray(observe_allowed, bool)
    return np.clip(cont, -1.0, 1.0), observe
