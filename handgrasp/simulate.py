"""Physics check of planned grasps in MuJoCo: does the hand hold the weight, and after a lift?

The model
---------
- **Hand**: the hand's URDF, compiled by MuJoCo with ``balanceinertia="true"``,
  ``fusestatic="false"``, ``strippath="true"`` (PAPER_NOTES.md). The palm (root link)
  is welded to the world at the planned palm pose; the world frame is the object frame
  of the plan. The URDF's joint damping (3-10 N m s/rad) and dry friction (5-12 N m)
  would lock actuators limited to 0.7 N m, so both are replaced: no dry friction, and
  the damping :attr:`SimSettings.kd` of the joint controller. Each joint gets a rotor
  armature :attr:`SimSettings.armature` (a geared motor's reflected inertia; it also
  keeps the 10-50 g links stable at a 2 ms step). Hand bodies are gravity-compensated
  (``gravcomp``), as the Allegro's own controller does: the capacity analysis leaves
  the fingers' weight out too. Hand geoms collide with the object only.
- **Joint control**: a PD controller around the planned joint angles with a
  feed-forward torque, clipped to the torque limits of :func:`~handgrasp.capacity.
  torque_limits`: ``tau = clip(tau_ff + kp (q_plan - q) - kd dq, -tau_max, tau_max)``.
  ``tau_ff = J^T f`` for the contact forces ``f`` planned by
  :func:`~handgrasp.capacity.plan_contact_forces`: the load (the object's weight in the
  current gravity direction) plus the largest internal squeeze that 80 % of the torque
  limits leave room for. The squeeze is thus planned as forces, not as a guessed
  penetration depth.
- **Object**: a free body with the given mass, its inertia from the mesh (uniform
  density), its collision shape the mesh when convex, else the convex pieces of its
  decomposition. Contacts use elliptic friction cones (``condim 3``) with the plan's mu,
  ``impratio`` :attr:`SimSettings.impratio` (stiff friction, less creep).

The tests
---------
- **hold**: settle without gravity for :attr:`SimSettings.settle_s`; then, from the
  settled state, each of the six gravity directions of the object frame in turn: the
  weight and the matching planned forces ramp in over :attr:`SimSettings.ramp_s` and
  stay for :attr:`SimSettings.load_s`. The drift is the largest displacement of the
  object's centre of mass [mm] and rotation [deg] relative to the palm, from the
  settled pose, over the loaded time. ``ok`` when the worst direction stays within
  :attr:`SimSettings.drift_mm` and :attr:`SimSettings.drift_deg`.
- **lift**: for every contact (promised or not): from the settled four-finger state,
  the other three fingers' forces are re-planned for three contacts, the lifted finger
  lets go (its feed-forward goes to zero, its PD holds its posture, and every one of
  its links stops colliding with the object: it is clear of it), a settle without
  gravity, then the six directions again, the drift measured from the four-finger
  settled pose (so what the lift itself moves counts).

Thresholds: 5 mm and 5 deg. An object that slips or drops moves centimetres within
the 0.3 s load window (free fall: 44 cm); a held one moves by the compliance of the
PD joints, a millimetre or two at the capacity.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from handgrasp.capacity import (
    GRAVITY,
    GRAVITY_DIRECTIONS,
    contact_jacobians,
    default_mass,
    held_capacity,
    plan_contact_forces,
    torque_limits,
)
from handgrasp.exceptions import InvalidArgumentError

if TYPE_CHECKING:
    from handgrasp.hands import Hand
    from handgrasp.polyhedron import Polyhedron
    from handgrasp.ranking import Plan, RankedGrasp

__all__ = [
    "GraspRunner",
    "GraspSim",
    "SimGrasp",
    "SimReport",
    "SimSettings",
    "StateSim",
    "TestResult",
    "simulate",
    "simulate_grasp",
]


@dataclass(frozen=True)
class SimSettings:
    """Simulation and controller settings (SI units)."""

    #: Integrator step [s].
    timestep: float = 0.002
    #: Settling time without gravity [s].
    settle_s: float = 0.2
    #: Time over which the weight ramps in [s].
    ramp_s: float = 0.05
    #: Time under full load [s].
    load_s: float = 0.3
    #: PD stiffness [N m/rad] and damping [N m s/rad] of every joint.
    kp: float = 3.0
    kd: float = 0.03
    #: Rotor armature of every joint [kg m^2].
    armature: float = 0.002
    #: MuJoCo's impratio (elliptic cones: ratio of frictional to normal impedance).
    impratio: float = 10.0
    #: Share of the torque limits the planned squeeze may use.
    torque_share: float = 0.8
    #: Drift thresholds: centre-of-mass displacement [mm] and rotation [deg].
    drift_mm: float = 5.0
    drift_deg: float = 5.0


@dataclass(frozen=True)
class SimGrasp:
    """What the simulation needs of a planned grasp (a ranking entry)."""

    rank: int
    #: Contacts [m] and outward normals, shape (n, 3), n = 4 for a plan's grasp (0..2
    #: initial, 3 is P4), 3 or 4 for a gait state.
    contacts: np.ndarray
    normals: np.ndarray
    #: Finger role -> contact index.
    assignment: Mapping[str, int]
    palm_position: np.ndarray
    palm_quaternion_wxyz: np.ndarray
    #: URDF joint name -> angle [rad].
    joints: Mapping[str, float]
    #: Contacts whose lift keeps force closure (the plan's promise).
    lift: tuple[int, ...]

    @staticmethod
    def from_ranked(g: RankedGrasp) -> SimGrasp:
        """From a :class:`~handgrasp.ranking.RankedGrasp`."""
        return SimGrasp(
            g.rank,
            np.asarray(g.contacts, float),
            np.asarray(g.normals, float),
            dict(g.ik.assignment),
            np.asarray(g.ik.palm_position, float),
            np.asarray(g.ik.palm_quaternion_wxyz, float),
            dict(g.ik.joints),
            tuple(g.lift),
        )

    @staticmethod
    def from_json(entry: Mapping[str, Any]) -> SimGrasp:
        """From a ``ranking`` entry of the plan JSON."""
        ik = entry["ik"]
        return SimGrasp(
            int(entry["rank"]),
            np.asarray(entry["contacts"], float),
            np.asarray(entry["normals"], float),
            {k: int(v) for k, v in entry["assignment"].items()},
            np.asarray(ik["palm_pose"]["position"], float),
            np.asarray(ik["palm_pose"]["quaternion_wxyz"], float),
            {k: float(v) for k, v in ik["joints"].items()},
            tuple(int(k) for k in entry["lift"]),
        )

    @staticmethod
    def from_gait_state(state: Mapping[str, Any], palm_pose: Mapping[str, Any]) -> SimGrasp:
        """From a ``states`` entry of the gait JSON and the gait's palm pose.

        The contacts are the state's, in its order; ``lift`` is empty (a state's lift
        is the next move, simulated as the next state).
        """
        contacts = state["contacts"]
        return SimGrasp(
            int(state["index"]),
            np.asarray([c["point"] for c in contacts], float),
            np.asarray([c["normal"] for c in contacts], float),
            {str(c["finger"]): k for k, c in enumerate(contacts)},
            np.asarray(palm_pose["position"], float),
            np.asarray(palm_pose["quaternion_wxyz"], float),
            {k: float(v) for k, v in state["joints"].items()},
            (),
        )

    def role_of(self, contact: int) -> str:
        """The finger touching ``contact``."""
        for role, idx in self.assignment.items():
            if idx == contact:
                return role
        raise KeyError(contact)


@dataclass(frozen=True)
class TestResult:
    """One hold or lift test over the six gravity directions."""

    #: True when every direction stays within the thresholds.
    ok: bool
    #: Worst drift over the directions [mm], [deg].
    drift_mm: float
    drift_deg: float
    #: Per direction (+x, -x, +y, -y, +z, -z): displacement [mm] and rotation [deg].
    per_direction_mm: tuple[float, ...]
    per_direction_deg: tuple[float, ...]

    def to_json(self) -> dict[str, Any]:
        return {"ok": self.ok, "drift_mm": self.drift_mm, "drift_deg": self.drift_deg}


@dataclass(frozen=True)
class GraspSim:
    """Hold and lift results of one grasp."""

    rank: int
    capacity_kg: float
    hold: TestResult
    #: One per contact 0..3: (contact, finger, promised, capacity_kg, result).
    lifts: tuple[tuple[int, str, bool, float, TestResult], ...]
    time_s: float

    def to_json(self) -> dict[str, Any]:
        return {
            "rank": self.rank,
            "capacity_kg": self.capacity_kg,
            "hold": self.hold.to_json(),
            "lifts": [
                {
                    "contact": c,
                    "finger": f,
                    "promised": p,
                    "capacity_kg": cap,
                    **r.to_json(),
                }
                for c, f, p, cap, r in self.lifts
            ],
        }


@dataclass(frozen=True)
class StateSim:
    """Hold result of one gait state (its own planned configuration)."""

    index: int
    capacity_kg: float
    hold: TestResult

    def to_json(self) -> dict[str, Any]:
        return {"index": self.index, "capacity_kg": self.capacity_kg, **self.hold.to_json()}


@dataclass(frozen=True)
class SimReport:
    """The result of :func:`simulate` (the ``handgrasp.sim/1`` document)."""

    source: str
    mu: float
    mass_kg: float
    settings: SimSettings
    grasps: tuple[GraspSim, ...]
    timings: dict[str, float] = field(default_factory=dict, compare=False)
    #: Gait states (empty for a plan).
    states: tuple[StateSim, ...] = ()

    def to_json(self) -> dict[str, Any]:
        doc: dict[str, Any] = {
            "schema": "handgrasp.sim/1",
            "source": self.source,
            "mu": self.mu,
            "mass_kg": self.mass_kg,
            "thresholds": {
                "drift_mm": self.settings.drift_mm,
                "drift_deg": self.settings.drift_deg,
            },
            "grasps": [g.to_json() for g in self.grasps],
        }
        if self.states:
            doc["states"] = [s.to_json() for s in self.states]
        doc["timings_s"] = {k: float(v) for k, v in self.timings.items()}
        return doc


# --------------------------------------------------------------------------- #
# The MuJoCo model.
# --------------------------------------------------------------------------- #

_HAND_GROUP = 2  # contype bit of hand geoms; the object's conaffinity


class _Scene:
    """A compiled MuJoCo model of the hand at a palm pose and the free object."""

    def __init__(
        self,
        hand: Hand,
        polyhedron: Polyhedron,
        grasp: SimGrasp,
        mass: float,
        mu: float,
        settings: SimSettings,
    ) -> None:
        import mujoco

        from handgrasp.ik.collision import object_geometry

        text = hand.urdf.read_text(encoding="utf-8")
        meshdir = hand.urdf.parent.parent / "meshes"
        inject = (
            '<mujoco><compiler balanceinertia="true" fusestatic="false" strippath="true" '
            f'discardvisual="true" meshdir="{meshdir}"/></mujoco>'
        )
        text = re.sub(r"(<robot[^>]*>)", lambda m: m.group(1) + inject, text, count=1)
        spec = mujoco.MjSpec.from_string(text)
        spec.option.timestep = settings.timestep
        spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
        spec.option.impratio = settings.impratio
        spec.option.gravity = [0.0, 0.0, 0.0]
        root = spec.body(hand.root_link)
        root.pos = grasp.palm_position.tolist()
        root.quat = (
            grasp.palm_quaternion_wxyz / np.linalg.norm(grasp.palm_quaternion_wxyz)
        ).tolist()
        for body in spec.bodies:
            if body.name != "world":
                body.gravcomp = 1.0
        limits = torque_limits(hand)
        finger_of_body: dict[str, str] = {}
        joint_child = {j.name: j.parent.name for j in spec.joints}
        for f in hand.fingers:
            for j in f.joints:
                finger_of_body[joint_child[j]] = f.role
            finger_of_body[f.tip_frame] = f.role
        self.finger_geoms: dict[str, list[int]] = {f.role: [] for f in hand.fingers}
        geom_roles: list[str | None] = []
        for geom in spec.geoms:
            geom.contype = _HAND_GROUP
            geom.conaffinity = 0
            geom.friction = [mu, 0.005, 0.0001]
            geom.condim = 3
            geom_roles.append(finger_of_body.get(geom.parent.name))
        self.actuated = list(hand.joint_names)
        for name in self.actuated:
            act = spec.add_actuator()
            act.name = f"act_{name}"
            act.target = name
            act.trntype = mujoco.mjtTrn.mjTRN_JOINT
            act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
            act.biastype = mujoco.mjtBias.mjBIAS_AFFINE
            act.gainprm[0] = settings.kp
            act.biasprm[0] = 0.0
            act.biasprm[1] = -settings.kp
            act.biasprm[2] = -settings.kd
            act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
            act.forcerange = [-limits[name], limits[name]]
        geo = object_geometry(polyhedron.mesh)
        obj = spec.worldbody.add_body(name="object")
        obj.add_freejoint()
        mesh = polyhedron.mesh
        com = np.asarray(mesh.center_mass, float)
        inertia = np.asarray(mesh.moment_inertia, float) * mass / float(abs(mesh.volume))
        obj.explicitinertial = True
        obj.mass = mass
        obj.ipos = com.tolist()
        obj.fullinertia = [
            inertia[0, 0],
            inertia[1, 1],
            inertia[2, 2],
            inertia[0, 1],
            inertia[0, 2],
            inertia[1, 2],
        ]
        for k, verts in enumerate(geo.vertices):
            spec.add_mesh(name=f"piece_{k}", uservert=np.asarray(verts).ravel().tolist())
            g = obj.add_geom(name=f"object_{k}", type=mujoco.mjtGeom.mjGEOM_MESH)
            g.meshname = f"piece_{k}"
            g.contype = 0
            g.conaffinity = _HAND_GROUP
            g.friction = [mu, 0.005, 0.0001]
            g.condim = 3
            g.density = 0.0
            g.rgba = [0.85, 0.55, 0.25, 1.0]
        spec.visual.headlight.ambient = [0.4, 0.4, 0.4]
        spec.visual.headlight.diffuse = [0.7, 0.7, 0.7]
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        m = self.model
        for gid, role in enumerate(geom_roles):
            if role is not None:
                self.finger_geoms[role].append(gid)
        self.qpos_of = {name: int(m.jnt_qposadr[m.joint(name).id]) for name in self.actuated}
        self.dof_of = {name: int(m.jnt_dofadr[m.joint(name).id]) for name in self.actuated}
        self.act_of = {name: m.actuator(f"act_{name}").id for name in self.actuated}
        for name in self.actuated:
            dof = self.dof_of[name]
            m.dof_damping[dof] = 0.0
            m.dof_frictionloss[dof] = 0.0
            m.dof_armature[dof] = settings.armature
        self.object_body = m.body("object").id
        self.object_qpos = int(m.jnt_qposadr[m.body_jntadr[self.object_body]])
        for name, value in grasp.joints.items():
            if name in self.qpos_of:
                self.data.qpos[self.qpos_of[name]] = value
        self.data.qpos[self.object_qpos : self.object_qpos + 7] = [0, 0, 0, 1, 0, 0, 0]
        self.q_plan = dict(grasp.joints)
        self.kp = settings.kp
        mujoco.mj_forward(m, self.data)
        self._mujoco = mujoco

    def set_control(self, torques: Mapping[str, float]) -> None:
        """PD targets at the planned angles with feed-forward ``torques`` [N m]."""
        for name in self.actuated:
            self.data.ctrl[self.act_of[name]] = self.q_plan[name] + torques.get(name, 0.0) / self.kp

    def object_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Centre of mass [m] and rotation matrix of the object (world = palm-fixed)."""
        d = self.data
        return np.array(d.xipos[self.object_body]), np.array(d.xmat[self.object_body]).reshape(3, 3)

    def step(self, n: int) -> None:
        self._mujoco.mj_step(self.model, self.data, nstep=n)

    def get_state(self) -> np.ndarray:
        spec = self._mujoco.mjtState.mjSTATE_INTEGRATION
        out = np.empty(self._mujoco.mj_stateSize(self.model, spec))
        self._mujoco.mj_getState(self.model, self.data, out, spec)
        return out

    def set_state(self, state: np.ndarray) -> None:
        spec = self._mujoco.mjtState.mjSTATE_INTEGRATION
        self._mujoco.mj_setState(self.model, self.data, state, spec)
        self._mujoco.mj_forward(self.model, self.data)

    def set_finger_collision(self, role: str, on: bool) -> None:
        for gid in self.finger_geoms[role]:
            self.model.geom_contype[gid] = _HAND_GROUP if on else 0


# --------------------------------------------------------------------------- #
# Tests.
# --------------------------------------------------------------------------- #


class _Forces:
    """Feed-forward torques for a set of contacts: J^T f for planned forces f."""

    def __init__(
        self,
        hand: Hand,
        grasp: SimGrasp,
        mu: float,
        contacts: Sequence[int],
        com: np.ndarray,
        share: float,
    ) -> None:
        self.hand = hand
        self.roles = [grasp.role_of(k) for k in contacts]
        self.points = grasp.contacts[list(contacts)]
        self.normals = grasp.normals[list(contacts)]
        self.jac = contact_jacobians(
            hand,
            grasp.palm_position,
            grasp.palm_quaternion_wxyz,
            grasp.joints,
            self.points,
            self.roles,
        )
        lim = torque_limits(hand)
        self.lims = [np.array([lim[j] for j in hand.finger(r).joints]) for r in self.roles]
        self.mu = mu
        self.com = com
        self.share = share

    def torques(self, weight: np.ndarray) -> dict[str, float]:
        """Joint torques holding the weight vector ``weight`` [N] plus the squeeze."""
        wrench = np.concatenate([weight, np.cross(self.com, weight)])
        f, _ok = plan_contact_forces(
            self.points,
            self.normals,
            self.mu,
            self.jac,
            self.lims,
            wrench,
            torque_share=self.share,
        )
        out: dict[str, float] = {}
        for role, jac, fi in zip(self.roles, self.jac, f, strict=True):
            for name, tau in zip(self.hand.finger(role).joints, jac.T @ fi, strict=True):
                out[name] = float(tau)
        return out


def _rotation_deg(r0: np.ndarray, r1: np.ndarray) -> float:
    c = (np.trace(r0.T @ r1) - 1.0) / 2.0
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


def _blend(a: Mapping[str, float], b: Mapping[str, float], s: float) -> dict[str, float]:
    keys = set(a) | set(b)
    return {k: (1 - s) * a.get(k, 0.0) + s * b.get(k, 0.0) for k in keys}


def _load_tests(
    scene: _Scene,
    forces: _Forces,
    start: np.ndarray,
    base_torques: Mapping[str, float],
    ref: tuple[np.ndarray, np.ndarray],
    mass: float,
    settings: SimSettings,
    watch: Callable[[], None] | None = None,
    directions: np.ndarray = GRAVITY_DIRECTIONS,
) -> TestResult:
    """The gravity directions, each from ``start``; drift from pose ``ref``.

    ``watch`` is called every 10 steps (video frames).
    """
    dt = settings.timestep
    n_ramp = max(1, round(settings.ramp_s / dt))
    n_load = max(1, round(settings.load_s / dt))
    chunk = 10
    mm, deg = [], []
    for d in directions:
        scene.set_state(start)
        weight = mass * GRAVITY * d
        loaded = forces.torques(weight)
        worst_mm = worst_deg = 0.0
        for k in range(0, n_ramp, chunk):
            s = min(1.0, (k + chunk) / n_ramp)
            scene.model.opt.gravity[:] = s * GRAVITY * d
            scene.set_control(_blend(base_torques, loaded, s))
            scene.step(chunk)
            if watch is not None:
                watch()
        scene.model.opt.gravity[:] = GRAVITY * d
        scene.set_control(loaded)
        for _ in range(0, n_load, chunk):
            scene.step(chunk)
            p, r = scene.object_pose()
            worst_mm = max(worst_mm, 1000.0 * float(np.linalg.norm(p - ref[0])))
            worst_deg = max(worst_deg, _rotation_deg(ref[1], r))
            if watch is not None:
                watch()
            elif worst_mm > 10 * settings.drift_mm:  # dropped: no need to watch it fall
                break
        mm.append(worst_mm)
        deg.append(worst_deg)
    scene.model.opt.gravity[:] = 0.0
    ok = max(mm) <= settings.drift_mm and max(deg) <= settings.drift_deg
    return TestResult(bool(ok), float(max(mm)), float(max(deg)), tuple(mm), tuple(deg))


class GraspRunner:
    """One grasp's MuJoCo scene, built once, on which hold and lift tests run.

    Each test settles from the planned configuration first (no gravity), so tests do
    not influence one another; the object mass may differ from test to test.
    """

    def __init__(
        self,
        hand: Hand,
        polyhedron: Polyhedron,
        grasp: SimGrasp,
        mu: float,
        *,
        settings: SimSettings | None = None,
    ) -> None:
        self.cfg = settings or SimSettings()
        self.hand, self.grasp, self.mu = hand, grasp, mu
        self.com = np.asarray(polyhedron.mesh.center_mass, float)
        self.volume = float(abs(polyhedron.mesh.volume))
        self.scene = _Scene(hand, polyhedron, grasp, 1.0, mu, self.cfg)
        self.initial = self.scene.get_state()
        self.mass0 = float(self.scene.model.body_mass[self.scene.object_body])
        self.inertia0 = np.array(self.scene.model.body_inertia[self.scene.object_body])
        self.n = len(grasp.contacts)
        self.full = _Forces(hand, grasp, mu, range(self.n), self.com, self.cfg.torque_share)
        self.squeeze = self.full.torques(np.zeros(3))
        self.capacity_kg, self.lift_capacity_kg = _capacity(hand, grasp, mu, self.com)

    def _settle(self, mass: float) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
        scene = self.scene
        model = scene.model
        model.body_mass[scene.object_body] = mass
        model.body_inertia[scene.object_body] = self.inertia0 * mass / self.mass0
        scene.set_state(self.initial)
        model.opt.gravity[:] = 0.0
        scene.set_control(self.squeeze)
        scene.step(max(1, round(self.cfg.settle_s / self.cfg.timestep)))
        return scene.get_state(), scene.object_pose()

    def hold(self, mass: float, **watch: Any) -> TestResult:
        """The hold test at ``mass`` [kg] (``watch``, ``directions``: see _load_tests)."""
        settled, ref = self._settle(mass)
        return _load_tests(
            self.scene, self.full, settled, self.squeeze, ref, mass, self.cfg, **watch
        )

    def lift(self, contact: int, mass: float, **watch: Any) -> TestResult:
        """The lift test of ``contact`` (0..3) at ``mass`` [kg]."""
        cfg = self.cfg
        scene = self.scene
        role = self.grasp.role_of(contact)
        keep = [k for k in range(self.n) if k != contact]
        three = _Forces(self.hand, self.grasp, self.mu, keep, self.com, cfg.torque_share)
        _settled, ref = self._settle(mass)
        squeeze3 = three.torques(np.zeros(3))
        scene.set_finger_collision(role, False)
        try:
            n_settle = max(1, round(cfg.settle_s / cfg.timestep))
            chunk = 10
            for k in range(0, n_settle, chunk):
                s = min(1.0, (k + chunk) / max(1, n_settle // 2))
                scene.set_control(_blend(self.squeeze, squeeze3, s))
                scene.step(chunk)
                if watch.get("watch") is not None:
                    watch["watch"]()
            after = scene.get_state()
            return _load_tests(scene, three, after, squeeze3, ref, mass, cfg, **watch)
        finally:
            scene.set_finger_collision(role, True)


def simulate_grasp(
    hand: Hand,
    polyhedron: Polyhedron,
    grasp: SimGrasp,
    mu: float,
    mass: float,
    *,
    settings: SimSettings | None = None,
    lifts: bool = True,
) -> GraspSim:
    """Hold test and (with ``lifts``) a lift test per contact of one grasp, at ``mass`` [kg]."""
    t0 = time.perf_counter()
    run = GraspRunner(hand, polyhedron, grasp, mu, settings=settings)
    hold = run.hold(mass)
    lift_results = []
    if lifts:
        for lifted in range(4):
            lift_results.append(
                (
                    lifted,
                    grasp.role_of(lifted),
                    lifted in grasp.lift,
                    run.lift_capacity_kg[lifted],
                    run.lift(lifted, mass),
                )
            )
    return GraspSim(
        grasp.rank, run.capacity_kg, hold, tuple(lift_results), time.perf_counter() - t0
    )


def _capacity(
    hand: Hand, grasp: SimGrasp, mu: float, com: np.ndarray
) -> tuple[float, tuple[float, ...]]:
    """Analytic capacity of the grasp and of each lift (the same LPs as ``plan``)."""
    n = len(grasp.contacts)
    cap = held_capacity(
        hand,
        grasp.contacts,
        grasp.normals,
        [grasp.role_of(k) for k in range(n)],
        grasp.palm_position,
        grasp.palm_quaternion_wxyz,
        grasp.joints,
        mu,
        com,
    )
    return cap.full.capacity_kg, tuple(c.capacity_kg for c in cap.lifts)


def simulate(
    plan_or_gait: Plan | Mapping[str, Any],
    *,
    mass: float | None = None,
    top: int | None = None,
    settings: SimSettings | None = None,
) -> SimReport:
    """Simulate the reached grasps of a plan: hold and lift tests (module docstring).

    Parameters
    ----------
    plan_or_gait : Plan or Mapping
        A plan (:func:`~handgrasp.ranking.plan`) or a ``handgrasp.plan/1`` document
        (the object and hand it names are loaded).
    mass : float, optional
        Object mass [kg]; default :func:`~handgrasp.capacity.default_mass`.
    top : int, optional
        Simulate only the first ``top`` reached grasps.
    settings : SimSettings, optional

    Raises
    ------
    InvalidArgumentError
        A non-positive mass or ``top``, or an argument that is neither a plan nor a
        plan document.
    """
    from handgrasp.ranking import Plan

    if isinstance(plan_or_gait, Plan):
        plan = plan_or_gait
        doc = plan.to_json()
        return simulate_document(
            doc, plan.polyhedron, plan.hand, mass=mass, top=top, settings=settings
        )
    if isinstance(plan_or_gait, Mapping):
        from handgrasp.cli import load_object
        from handgrasp.hands import load_hand

        try:
            obj = plan_or_gait["object"]
            poly = load_object(str(obj["source"]).removeprefix("builtin:"), float(obj["scale"]))
            hand = load_hand(str(plan_or_gait["hand"]["name"]))
        except (KeyError, TypeError) as exc:
            raise InvalidArgumentError(
                "plan_or_gait", f"missing {exc}", "a handgrasp.plan/1 document"
            ) from None
        return simulate_document(plan_or_gait, poly, hand, mass=mass, top=top, settings=settings)
    raise InvalidArgumentError(
        "plan_or_gait", type(plan_or_gait).__name__, "a Plan or a handgrasp.plan/1 document"
    )


def _check_mass_top(mass: Any, top: Any) -> None:
    if mass is not None and (
        isinstance(mass, bool)
        or not isinstance(mass, int | float)
        or not (math.isfinite(mass) and mass > 0)
    ):
        raise InvalidArgumentError("mass", mass, "a positive number of kilograms")
    if top is not None and (isinstance(top, bool) or not isinstance(top, int) or top < 1):
        raise InvalidArgumentError("top", top, "a positive integer")


def simulate_document(
    doc: Mapping[str, Any],
    polyhedron: Polyhedron,
    hand: Hand,
    *,
    mass: float | None = None,
    top: int | None = None,
    settings: SimSettings | None = None,
) -> SimReport:
    """:func:`simulate` on a plan document whose object and hand are given."""
    _check_mass_top(mass, top)
    schema = doc.get("schema")
    if schema not in ("handgrasp.plan/1", "handgrasp.gait/1"):
        raise InvalidArgumentError(
            "plan_or_gait", schema, "a handgrasp.plan/1 or handgrasp.gait/1 document"
        )
    m = default_mass(polyhedron) if mass is None else float(mass)
    if schema == "handgrasp.gait/1":
        return _simulate_gait(doc, polyhedron, hand, m, top, settings)
    mu = float(doc["mu"])
    entries = [e for e in doc["ranking"] if e.get("feasible")]
    if top is not None:
        entries = entries[:top]
    t0 = time.perf_counter()
    sims = tuple(
        simulate_grasp(hand, polyhedron, SimGrasp.from_json(e), mu, m, settings=settings)
        for e in entries
    )
    elapsed = time.perf_counter() - t0
    timings = {"simulate": elapsed}
    if sims:
        timings["per_grasp"] = elapsed / len(sims)
    return SimReport(str(doc["object"]["source"]), mu, m, settings or SimSettings(), sims, timings)


def _simulate_gait(
    doc: Mapping[str, Any],
    polyhedron: Polyhedron,
    hand: Hand,
    mass: float,
    top: int | None,
    settings: SimSettings | None,
) -> SimReport:
    """Hold test of each gait state in order, each from its own planned configuration.

    The moves between states are not integrated: each state starts from the joints the
    gait planned for it, with the fingers not in contact where the gait put them.
    """
    mu = float(doc["mu"])
    states = list(doc["states"])
    if top is not None:
        states = states[:top]
    t0 = time.perf_counter()
    out = []
    for state in states:
        sg = SimGrasp.from_gait_state(state, doc["palm_pose"])
        run = GraspRunner(hand, polyhedron, sg, mu, settings=settings)
        out.append(StateSim(sg.rank, run.capacity_kg, run.hold(mass)))
    elapsed = time.perf_counter() - t0
    return SimReport(
        str(doc["object"]["source"]),
        mu,
        mass,
        settings or SimSettings(),
        (),
        {"simulate": elapsed},
        tuple(out),
    )


def record_video(
    doc: Mapping[str, Any],
    polyhedron: Polyhedron,
    hand: Hand,
    report: SimReport,
    path: Any,
    *,
    width: int = 480,
    height: int = 360,
    fps: int = 30,
) -> None:
    """Render the first simulated grasp's hold and promised lifts (gravity -z) to MP4.

    Needs an OpenGL backend for MuJoCo's offscreen renderer (``MUJOCO_GL=egl`` or
    ``osmesa``) and imageio with imageio-ffmpeg. The file is written to a temporary
    name and renamed.
    """
    import os

    import imageio.v2 as imageio
    import mujoco

    first = report.grasps[0]
    entry = next(e for e in doc["ranking"] if int(e["rank"]) == first.rank)
    grasp = SimGrasp.from_json(entry)
    cfg = report.settings
    run = GraspRunner(hand, polyhedron, grasp, report.mu, settings=cfg)
    renderer = mujoco.Renderer(run.scene.model, height, width)
    cam = mujoco.MjvCamera()
    cam.lookat[:] = np.asarray(polyhedron.mesh.center_mass, float)
    cam.distance = 4.0 * polyhedron.size
    cam.azimuth, cam.elevation = 135.0, -25.0
    frames: list[Any] = []
    every = max(1, round(1.0 / (fps * cfg.timestep * 10)))
    tick = [0]

    def watch() -> None:
        tick[0] += 1
        if tick[0] % every == 0:
            renderer.update_scene(run.scene.data, cam)
            frames.append(renderer.render().copy())

    down = np.array([[0.0, 0.0, -1.0]])
    run.hold(report.mass_kg, watch=watch, directions=down)
    for contact in grasp.lift:
        run.lift(contact, report.mass_kg, watch=watch, directions=down)
    renderer.close()
    target = os.fspath(path)
    tmp = target + ".part.mp4"
    imageio.mimwrite(tmp, frames, fps=fps, macro_block_size=1)
    os.replace(tmp, target)
