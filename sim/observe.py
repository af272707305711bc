"""Ground-truth observations of the sim: what the world state is refreshed from every tick.

:func:`observe` reads joints, gripper, TCP, containers, lids, blocks and contacts straight from
MuJoCo (no perception noise; the perception layer renders and detects markers separately). It is
called once per tick of the tree, so it is kept cheap (tens of microseconds).
"""

from __future__ import annotations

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


def scan_contacts(model: mujoco.MjModel, data: mujoco.MjData, index: ModelIndex) -> list[Contact]:
    """Contact pairs that involve a robot body or a block in the current ``data.contact``.

    Runs after every physics step, over a handful of contacts: a plain loop over Python lists
    beats numpy's per-call overhead here.
    """
    if data.ncon == 0:
        return []
    con = data.contact
    kind, label = index.geom_kind_list, index.geom_label_list
    efc_force = data.efc_force
    pairs: dict[tuple[int, int], float] = {}
    for (g1, g2), adr in zip(con.geom.tolist(), con.efc_address.tolist()):
        k1, k2 = kind[g1], kind[g2]
        if adr < 0 or (k1 == ENV and k2 == ENV):
            continue
        key = (label[g2], label[g1]) if k2 > k1 else (label[g1], label[g2])  # robot, else block, first
        pairs[key] = pairs.get(key, 0.0) + float(efc_force[adr])  # elliptic cones: row 0 is normal
    names = index.labels
    return [Contact(names[a], names[b], f) for (a, b), f in pairs.items()]


def _T(p: np.ndarray, xmat: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = xmat.reshape(3, 3)
    T[:3, 3] = p
    return T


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
        blocks[bid] = _T(qpos[qadr : qadr + 3], R)
        v = qvel[dadr : dadr + 6]
        speeds[bid] = (float(np.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2)), float(np.sqrt(v[3] ** 2 + v[4] ** 2 + v[5] ** 2)))
    contacts = sim.contacts()
    touching: dict[str, list[str]] = {}
    for con in contacts:
        if con.a in ix.finger_names and con.b in blocks:
            touching.setdefault(con.b, []).append(con.a)
    return SimObservation(
        time=float(d.time),
        q=qpos[ix.arm_qpos].copy(),
        dq=qvel[ix.arm_dof].copy(),
        gripper_width=float(qpos[ix.finger_qpos[0]] + qpos[ix.finger_qpos[1]]),
        T_world_tcp=T_world_tcp,
        containers={cid: _T(xpos[b], xmat[b]) for cid, b in ix.containers.items()},
        lid_angles={cid: float(qpos[qadr]) for cid, (qadr, _) in ix.lids.items()},
        blocks=blocks,
        block_speeds=speeds,
        finger_contacts={k: tuple(sorted(v)) for k, v in touching.items()},
        contacts=contacts,
    )
