"""Ground-truth observations of the sim: what the world state is refreshed from every tick.

:func:`observe` reads joints, gripper, TCP, containers, lids, blocks and contacts straight from
MuJoCo (no perception noise; the perception layer renders and detects markers separately). It is
called once per tick of the tree, so it is kept cheap (tens of microseconds).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import mujoco
import numpy as np

from handloop.executive import world
from handloop.sim.builder import ENV, ModelIndex


class Contact(NamedTuple):
    """A touching pair in one physics step: ``a`` the moving side (robot body, else block), ``b``
    what it touches, ``force`` the summed normal force (N) over the pair's contact points."""

    a: str
    b: str
    force: float


@dataclass
class SimObservation:
    """The world as the sim knows it at ``time`` (s). Poses are 4x4 ``T_world_x``."""

    time: float
    q: np.ndarray  # (7,) arm joints, rad
    dq: np.ndarray  # (7,) rad/s
    gripper_width: float  # m
    T_world_tcp: np.ndarray
    containers: dict[str, np.ndarray]
    lid_angles: dict[str, float]  # container id -> rad, 0 = closed
    blocks: dict[str, np.ndarray]
    block_speeds: dict[str, tuple[float, float]]  # block id -> (linear m/s, angular rad/s)
    finger_contacts: dict[str, tuple[str, ...]]  # block id -> finger bodies touching it
    contacts: list[Contact] = field(default_factory=list)

    def holds(self, block: str) -> bool:
        """Both fingers touch the block."""
        return len(self.finger_contacts.get(block, ())) == 2

    def to_world(self) -> world.Observation:
        """The executive's observation (``executive.world.Observation``) of the same moment."""
        return world.Observation(
            time=self.time, q=self.q, gripper_width=self.gripper_width, T_world_tcp=self.T_world_tcp,
            containers=self.containers, lid_angles=self.lid_angles, blocks=self.blocks,
            finger_contacts={b: len(self.finger_contacts.get(b, ())) for b in self.blocks},
        )


class ContactScanner:
    """Reads the contact pairs of robot bodies and blocks out of ``data.contact`` after a physics step.

    Runs after every physics step (1 kHz), over a handful of contacts: a plain loop over Python
    lists beats numpy's per-call overhead here, and what a geom pair is reported as (its two
    labels, the moving side first, or nothing for two environment geoms) is looked up once per
    pair and kept.
    """

    def __init__(self, index: ModelIndex) -> None:
        self.index = index
        self._pairs: dict[tuple[int, int], tuple[str, str] | None] = {}
        self._geom: list[list[int]] = []  # the last step's contacts: geom pairs, constraint rows,
        self._adr: list[int] = []  # and which of them are reported under what name
        self._rows: list[tuple[tuple[str, str], int]] = []

    def _pair(self, g1: int, g2: int) -> tuple[str, str] | None:
        ix = self.index
        k1, k2 = ix.geom_kind_list[g1], ix.geom_kind_list[g2]
        if k1 == ENV and k2 == ENV:
            key = None
        else:
            a, b = ix.geom_label_list[g1], ix.geom_label_list[g2]
            if k2 > k1:  # robot, else block, first
                a, b = b, a
            key = (ix.labels[a], ix.labels[b])
        self._pairs[(g1, g2)] = key
        return key

    def forces(self, data: mujoco.MjData) -> dict[tuple[str, str], float]:
        """(moving side, what it touches) -> summed normal force (N) over the pair's contact points."""
        if data.ncon == 0:
            return {}
        con = data.contact
        geom, adr = con.geom.tolist(), con.efc_address.tolist()
        if geom != self._geom or adr != self._adr:
            # The contacts usually stay the same from one step to the next: which of them count,
            # under what name and in which constraint row is worked out only when they change.
            self._geom, self._adr = geom, adr
            self._rows = [(key, a) for (g1, g2), a in zip(geom, adr) if a >= 0
                          and (key := self._pairs[(g1, g2)] if (g1, g2) in self._pairs else self._pair(g1, g2)) is not None]
        efc_force = data.efc_force
        out: dict[tuple[str, str], float] = {}
        for key, a in self._rows:
            out[key] = out.get(key, 0.0) + float(efc_force[a])  # elliptic cones: row 0 is normal
        return out


def scan_contacts(model: mujoco.MjModel, data: mujoco.MjData, index: ModelIndex) -> list[Contact]:
    """Contact pairs that involve a robot body or a block in the current ``data.contact``."""
    return [Contact(a, b, f) for (a, b), f in ContactScanner(index).forces(data).items()]


def pose_of(p: np.ndarray, xmat: np.ndarray) -> np.ndarray:
    """A 4x4 transform from a position and a row-major 3x3 rotation (9 values, as MuJoCo keeps them)."""
    m, (x, y, z) = xmat.tolist(), p.tolist()
    return np.array([[m[0], m[1], m[2], x], [m[3], m[4], m[5], y], [m[6], m[7], m[8], z], [0.0, 0.0, 0.0, 1.0]])


def observe(sim) -> SimObservation:
    """Everything the world state needs from the sim now. ``sim`` is a ``SimRobot``."""
    d = sim.data
    ix = sim.index
    T_world_tcp = sim.tcp_pose()  # also brings body poses up to date with the joints
    qpos, qvel, xpos, xmat = d.qpos, d.qvel, d.xpos, d.xmat
    blocks, speeds = {}, {}
    R = np.empty(9)
    for bid, (_, qadr, dadr) in ix.blocks.items():
        mujoco.mju_quat2Mat(R, qpos[qadr + 3 : qadr + 7])
        blocks[bid] = pose_of(qpos[qadr : qadr + 3], R)
        vx, vy, vz, wx, wy, wz = qvel[dadr : dadr + 6].tolist()
        speeds[bid] = (math.sqrt(vx * vx + vy * vy + vz * vz), math.sqrt(wx * wx + wy * wy + wz * wz))
    touching: dict[str, list[str]] = {}
    for a, b in sim.contact_pairs():
        if a in ix.finger_names and b in blocks:
            touching.setdefault(b, []).append(a)
    return SimObservation(
        time=d.time,
        q=qpos[ix.arm_qpos].copy(),
        dq=qvel[ix.arm_dof].copy(),
        gripper_width=float(qpos[ix.finger_qpos[0]] + qpos[ix.finger_qpos[1]]),
        T_world_tcp=T_world_tcp,
        containers=sim.container_poses(),
        lid_angles={cid: float(qpos[qadr]) for cid, (qadr, _) in ix.lids.items()},
        blocks=blocks,
        block_speeds=speeds,
        finger_contacts={k: tuple(sorted(v)) for k, v in touching.items()},
        contacts=sim.contacts(),
    )
