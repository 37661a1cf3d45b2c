"""Geometry of the ring track: rail nodes round the ring, sleepers, joints, node frames.

Arc length s runs from sleeper 1 (s = 0) in the direction of increasing sleeper number.
Every node carries its own frame: x tangent to the ring (increasing s), y towards the
ring centre (lateral, gauge side), z up. DOFs are expressed in these frames, so a
node's x, y, z are the rig's longitudinal, lateral and vertical directions. The rail
is a polygon of straight elements on the ring's circle: the faceting couples radial
and tangential motion exactly as a curved beam does in the limit of short elements.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from solver_bridge.schema import ParameterError
from solver_bridge.track_parameters import TrackParameters

_JOINT_SLEEPER_TOL_M = 1e-6


def ring_frame(theta_rad: float) -> NDArray[np.float64]:
    """Rows: the node's x (tangent), y (inward), z (up) axes in global coordinates."""
    c, s = math.cos(theta_rad), math.sin(theta_rad)
    return np.array([[-s, c, 0.0], [-c, -s, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class RingMesh:
    """Nodes, their frames and the element connectivity of the ring track.

    Attributes
    ----------
    positions : (n_nodes, 3) global node positions, m (rail centroid at z = 0).
    frames : (n_nodes, 3, 3) node frames (rows are the node's x, y, z axes).
    rail_arc_m : (n_rail,) arc position of each rail node, m; rail nodes are 0..n_rail-1
        in arc order (a joint contributes two coincident nodes).
    rail_elements : (n, 2) node pairs of rail beam elements.
    sleeper_elements : (n, 2) node pairs of sleeper beam elements.
    sleeper_arc_m : (n_sleepers,) arc position of each sleeper, m.
    rail_node_at_sleeper, seat_node_at_sleeper : (n_sleepers,) node indices: the rail
        (its head, with a flexible web) over each sleeper, and the sleeper's rail seat.
    rail_seat_node_at_sleeper : (n_sleepers,) the rail node the fastening holds (the foot
        beam's with a flexible web, else ``rail_node_at_sleeper``).
    n_rail_beams : 1, or 2 with a flexible web: nodes ``n_rail .. 2 n_rail - 1`` are then
        the foot beam's, station by station under the head nodes ``0 .. n_rail - 1``.
    sleeper_nodes : (n_sleepers, n_per_sleeper) node indices along each sleeper.
    sleeper_node_weights : (n_per_sleeper,) share of the pad carried by each node.
    joints : (n_joints, 2) node pairs (end of one section, start of the next).
    joint_arc_m : (n_joints,) arc positions of the joints, m.
    clipped : (n_sleepers,) bool, whether each sleeper's rail seat is clipped.
    """

    positions: NDArray[np.float64]
    frames: NDArray[np.float64]
    rail_arc_m: NDArray[np.float64]
    rail_elements: NDArray[np.int64]
    sleeper_elements: NDArray[np.int64]
    sleeper_arc_m: NDArray[np.float64]
    rail_node_at_sleeper: NDArray[np.int64]
    seat_node_at_sleeper: NDArray[np.int64]
    sleeper_nodes: NDArray[np.int64]
    sleeper_node_weights: NDArray[np.float64]
    joints: NDArray[np.int64]
    joint_arc_m: NDArray[np.float64]
    clipped: NDArray[np.bool_]
    circumference_m: float
    rail_seat_node_at_sleeper: NDArray[np.int64]
    n_rail_beams: int = 1

    @property
    def n_nodes(self) -> int:
        return int(self.positions.shape[0])

    @property
    def n_rail_nodes(self) -> int:
        """Rail stations round the ring (the head's nodes, in arc order)."""
        return int(self.rail_arc_m.shape[0])

    @property
    def n_rail_block_nodes(self) -> int:
        """Every rail node (head and foot beams): the leading block of the DOF vector."""
        return self.n_rail_beams * self.n_rail_nodes

    @property
    def head_elements(self) -> NDArray[np.int64]:
        """The rail elements the wheels run on (the head beam's), in arc order of creation."""
        return self.rail_elements[: self.rail_elements.shape[0] // self.n_rail_beams]


def build_ring_mesh(params: TrackParameters) -> RingMesh:
    """Mesh the ring from the layout, joints and mesh density in ``params``."""
    lay, msh, slp = params.layout, params.mesh, params.sleeper
    C = lay.circumference_m
    R = 0.5 * lay.ring_diameter_m
    spans = np.asarray(lay.spans_m(), float)
    n_sl = lay.n_sleepers
    sleeper_arc = np.concatenate([[0.0], np.cumsum(spans)[:-1]])
    s_sensor = sleeper_arc[lay.sensor_sleeper - 1]
    joint_arc = np.sort(np.mod(s_sensor + np.asarray(params.joints.arc_positions_from_sensor_m, float), C))
    if len(joint_arc) > 1 and np.min(np.diff(np.concatenate([joint_arc, [joint_arc[0] + C]]))) < 1e-3:
        raise ParameterError("joints.arc_positions_from_sensor_m", "two joints closer than 1 mm")
    h_target = float(np.mean(spans)) / msh.rail_elements_per_span

    # key points: sleepers and joints, in arc order
    keys = [(s, "sleeper", j) for j, s in enumerate(sleeper_arc)]
    for k, s in enumerate(joint_arc):
        d = np.abs(((sleeper_arc - s + 0.5 * C) % C) - 0.5 * C)
        j = int(np.argmin(d))
        if d[j] < 1e-3:
            raise ParameterError(
                "joints.arc_positions_from_sensor_m",
                f"joint {k + 1} lies on sleeper {j + 1}; put joints between sleepers",
            )
        keys.append((s, "joint", k))
    keys.sort(key=lambda t: t[0])

    rail_arc: list[float] = []
    rail_node_at_sleeper = np.zeros(n_sl, dtype=np.int64)
    joints: list[tuple[int, int]] = []
    joint_start_nodes: list[int] = []
    elements: list[tuple[int, int]] = []
    prev_node: int | None = None
    first_node = 0
    for idx, (s, kind, j) in enumerate(keys):
        if kind == "sleeper":
            node = len(rail_arc)
            rail_arc.append(s)
            rail_node_at_sleeper[j] = node
            if prev_node is not None:
                elements.append((prev_node, node))
            cur = node
        else:
            end = len(rail_arc)
            rail_arc.append(s)
            start = len(rail_arc)
            rail_arc.append(s)
            if prev_node is not None:
                elements.append((prev_node, end))
            joints.append((end, start))
            joint_start_nodes.append(start)
            cur = start
            if idx == 0:
                first_node = end
        # interior nodes up to the next key point
        s_next = keys[idx + 1][0] if idx + 1 < len(keys) else keys[0][0] + C
        n_el = max(1, int(math.ceil((s_next - s) / h_target - 1e-9)))
        last = cur
        for e in range(1, n_el):
            node = len(rail_arc)
            rail_arc.append(s + (s_next - s) * e / n_el)
            elements.append((last, node))
            last = node
        prev_node = last
    # close the ring
    elements.append((prev_node, first_node))  # type: ignore[arg-type]
    rail_arc_arr = np.mod(np.asarray(rail_arc), C)
    n_rail = len(rail_arc)

    theta_rail = rail_arc_arr / R
    rail = params.rail
    beams = 2 if rail.flexible_web else 1
    rail_frames = np.stack([ring_frame(t) for t in theta_rail])
    if beams == 1:
        heights = [0.0]
    else:  # head and foot beams at their own centroids (z = 0 at the whole rail's)
        from solver_bridge.rail_section import s7_split

        sp = s7_split()
        heights = [sp.upper.centroid_height_m - rail.centroid_height_m, sp.lower.centroid_height_m - rail.centroid_height_m]
    positions = [np.column_stack([R * np.cos(theta_rail), R * np.sin(theta_rail), np.full(n_rail, zb)]) for zb in heights]
    frames = [rail_frames for _ in heights]
    head_elements = np.asarray(elements, dtype=np.int64)
    rail_elements = np.vstack([head_elements + b * n_rail for b in range(beams)])
    # a joint's spring acts at the whole rail's centroid from the head beam's end nodes (the
    # fishplates grip the web; the foot beams' ends meet free, tied to the head's in the
    # vertical plane at the cut)
    joint_pairs = np.asarray(joints, dtype=np.int64).reshape(-1, 2)

    # sleepers: radial bars, rail seat at rail_seat_offset_m from the sleeper middle
    n_el_s = msh.sleeper_elements
    half = 0.5 * slp.length_m
    seat = slp.rail_seat_offset_m
    # local coordinate eta along the inward radial from the seat: sleeper spans
    # [-half - seat, half - seat]; nodes split the two sides proportionally
    n_out = max(1, round(n_el_s * (half + seat) / slp.length_m))
    n_in = max(1, n_el_s - n_out)
    eta = np.concatenate([np.linspace(-(half + seat), 0.0, n_out + 1), np.linspace(0.0, half - seat, n_in + 1)[1:]])
    seat_local = n_out
    w = np.zeros(eta.size)
    seg = np.diff(eta)
    w[:-1] += 0.5 * seg
    w[1:] += 0.5 * seg
    w /= w.sum()
    z_sleeper = -(rail.centroid_height_m + 0.5 * slp.height_m)
    n_per = eta.size
    sleeper_nodes = np.zeros((n_sl, n_per), dtype=np.int64)
    seat_nodes = np.zeros(n_sl, dtype=np.int64)
    sl_elements: list[tuple[int, int]] = []
    base = beams * n_rail
    for j in range(n_sl):
        th = sleeper_arc[j] / R
        fr = ring_frame(th)
        p0 = np.array([R * math.cos(th), R * math.sin(th), z_sleeper])
        pts = p0[None, :] + eta[:, None] * fr[1][None, :]
        ids = base + np.arange(n_per)
        sleeper_nodes[j] = ids
        seat_nodes[j] = ids[seat_local]
        positions.append(pts)
        frames.append(np.repeat(fr[None], n_per, axis=0))
        sl_elements.extend((int(ids[i]), int(ids[i + 1])) for i in range(n_per - 1))
        base += n_per

    clipped = np.zeros(n_sl, dtype=bool)
    clipped[np.asarray(lay.clipped_sleepers, dtype=np.int64) - 1] = True
    return RingMesh(
        positions=np.vstack(positions),
        frames=np.vstack(frames),
        rail_arc_m=rail_arc_arr,
        rail_elements=rail_elements,
        sleeper_elements=np.asarray(sl_elements, dtype=np.int64),
        sleeper_arc_m=sleeper_arc,
        rail_node_at_sleeper=rail_node_at_sleeper,
        seat_node_at_sleeper=seat_nodes,
        sleeper_nodes=sleeper_nodes,
        sleeper_node_weights=w,
        joints=joint_pairs,
        joint_arc_m=joint_arc,
        clipped=clipped,
        circumference_m=C,
        rail_seat_node_at_sleeper=rail_node_at_sleeper + (beams - 1) * n_rail,
        n_rail_beams=beams,
    )
