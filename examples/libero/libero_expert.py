"""A scripted expert for LIBERO tasks: it reads the task's BDDL goal (`On`, `In`, `Open`, `Close`,
`TurnOn`, `TurnOff`) and privileged simulator state (every body, geom and site pose of the MuJoCo
model robosuite built) and drives the same OSC_POSE end-effector delta controller a policy
drives, with the same 7-D action (delta xyz / 0.05 m, delta axis-angle / 0.5 rad, gripper -1 open
+1 close): approach, grasp, lift, carry, place, release; open / close drawers by their handle;
turn a stove knob. Goals with several predicates are done one after another (libero_10).

    examples/libero/.venv/bin/python examples/libero/libero_expert.py --task-suite libero_object \\
        --tasks 0-9 --episodes 10                        # success per task, no rendering
    ... --record DIR --camera-size 256 --episodes 50      # LeRobot v3.0 dataset of successes

Initial states are disjoint from the evaluation's: the official evaluation starts episode e of a
task from the suite's init state e (`get_task_init_states`, 50 per task). The expert instead
starts from the task's own placement sampler (`env.reset()` draws object poses inside the BDDL's
regions) seeded with `--seed-base + k` (k = 0, 1, ...; default base 100000, far from LIBERO's
seed 0), and every drawn state is compared with all 50 official init states of the task: one
within 1 mm / 0.01 rad of any official state's objects is skipped (and counted), so no recorded
episode starts where an evaluation episode starts. `--from-official-init` runs the expert from the
official states instead (to measure it; never for recording).

Only successful episodes are recorded (`--record`): upright agent-view + wrist images, the 8-D
state, the 7-D action, the task string; `lerobot_writer.py` writes the dataset. The action's gripper
is stored, by `--gripper`, as `open1` (default: 1 = open, 0 = closed, what this folder's client
decodes with `open > 0.5 -> -1`, so a policy trained on it drives the evaluation unchanged) or
`env` (the env's own -1 = open, +1 = closed)."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from typing import List, Optional

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import libero_env as le  # noqa: E402

POS_SCALE = 0.05  # OSC_POSE output_max (m per unit action)
ROT_SCALE = 0.5  # rad per unit action
OPEN, CLOSE = -1.0, 1.0


class ExpertFailure(RuntimeError):
    """The expert cannot do this goal (unsupported predicate or geometry it does not know)."""


# ---- geometry from the MuJoCo model ----------------------------------------------------------

def rot_z(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# The grip site's frame pointing straight down with the fingers closing along world y at yaw 0
# (columns: closing axis, the other horizontal axis, approach).
R_DOWN = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def rot_axis(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation by `angle` about the unit vector `axis` (Rodrigues)."""
    k = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * kx + (1 - math.cos(angle)) * kx @ kx


def mat_log(r: np.ndarray) -> np.ndarray:
    """Rotation matrix -> axis * angle."""
    cos = max(-1.0, min(1.0, (np.trace(r) - 1.0) / 2.0))
    angle = math.acos(cos)
    if angle < 1e-7:
        return np.zeros(3)
    if math.pi - angle < 1e-4:
        axis = np.sqrt(np.maximum((np.diag(r) + 1.0) / 2.0, 0.0))
        i = int(np.argmax(axis))
        axis = r[:, i] + np.eye(3)[i]
        return axis / np.linalg.norm(axis) * angle
    axis = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]]) / (2.0 * math.sin(angle))
    return axis * angle


def wrap_half_pi(a: float) -> float:
    """An angle modulo pi, into [-pi/2, pi/2) (a two-finger grasp is symmetric under a half turn)."""
    return (a + math.pi / 2) % math.pi - math.pi / 2


class Scene:
    """Privileged state of one LIBERO environment: names -> bodies, geoms and sites of the model."""

    def __init__(self, env):
        self.env = env
        self.e = env.env
        self.m = self.e.sim.model._model
        self.d = self.e.sim.data._data
        self.grip_site = self.m.site("gripper0_grip_site").id
        self.robot_geoms = {g for g in range(self.m.ngeom) if self._body_name(self.m.geom_bodyid[g]).startswith(("robot0_", "gripper0_", "mount0_"))}

    def _body_name(self, b: int) -> str:
        return self.m.body(b).name

    def eef(self):
        return self.d.site_xpos[self.grip_site].copy(), self.d.site_xmat[self.grip_site].reshape(3, 3).copy()

    def body_of(self, name: str) -> int:
        if name in self.e.obj_body_id:
            return self.e.obj_body_id[name]
        try:
            return self.m.body(name).id
        except KeyError:
            try:
                return self.m.body(name + "_main").id
            except KeyError:
                raise ExpertFailure(f"no body for {name!r}") from None

    def subtree_geoms(self, body: int, collision_only: bool = True) -> List[int]:
        bodies = {body}
        for b in range(body + 1, self.m.nbody):
            if self.m.body_parentid[b] in bodies:
                bodies.add(b)
        out = []
        for g in range(self.m.ngeom):
            if self.m.geom_bodyid[g] in bodies:
                if collision_only and self.m.geom_contype[g] == 0 and self.m.geom_conaffinity[g] == 0:
                    continue
                out.append(g)
        return out

    def geom_corners(self, g: int) -> np.ndarray:
        """The 8 corners of geom g's local bounding box, in world coordinates."""
        aabb = self.m.geom_aabb[g]
        c, h = aabb[:3], aabb[3:]
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        local = c + signs * h
        return self.d.geom_xpos[g] + local @ self.d.geom_xmat[g].reshape(3, 3).T

    def aabb(self, name: str):
        """World axis-aligned box (lo, hi) of the collision geoms of `name`'s body subtree."""
        geoms = self.subtree_geoms(self.body_of(name))
        if not geoms:
            raise ExpertFailure(f"{name!r} has no collision geoms")
        pts = np.concatenate([self.geom_corners(g) for g in geoms])
        return pts.min(0), pts.max(0)

    def footprint(self, name: str):
        """(centre xy, half extents (a, b) with a <= b, angle of the short axis) of `name`'s
        collision geoms, in the object's own horizontal frame."""
        b = self.body_of(name)
        r = self.d.xmat[b].reshape(3, 3)
        yaw = math.atan2(r[1, 0], r[0, 0])
        pts = np.concatenate([self.geom_corners(g) for g in self.subtree_geoms(b)])
        rz = rot_z(yaw)
        local = (pts - self.d.xpos[b]) @ rz
        lo, hi = local.min(0), local.max(0)
        centre = self.d.xpos[b][:2] + (rz @ ((lo + hi) / 2))[:2]
        half = (hi - lo)[:2] / 2
        if half[0] <= half[1]:
            return centre, half, yaw
        return centre, half[::-1], yaw + math.pi / 2

    def body_pos(self, name: str) -> np.ndarray:
        return self.d.xpos[self.body_of(name)].copy()

    def site_pos(self, name: str) -> np.ndarray:
        return self.d.site_xpos[self.m.site(name).id].copy()

    def clearance(self, grip: np.ndarray, yaw: float, exclude: str) -> float:
        """The smallest distance from the open hand at a top-down grasp (grip site at `grip`,
        fingers closing along yaw's axis) to any collision geom except the robot's, `exclude`'s
        and those below the fingertips (the table)."""
        boxes = []
        for g in range(self.m.ngeom):
            if g in self.robot_geoms or (self.m.geom_contype[g] == 0 and self.m.geom_conaffinity[g] == 0):
                continue
            c = self.geom_corners(g)
            boxes.append((g, c.min(0), c.max(0)))
        own = set(self.subtree_geoms(self.body_of(exclude)))
        close = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
        other = np.array([math.cos(yaw), math.sin(yaw), 0.0])
        # Fingers (8 cm apart, open) up to 6 cm above the grip site, then the hand (~22 x 7 cm).
        fingers = [grip + close * u + other * v + [0, 0, h] for u in (-0.045, 0.0, 0.045) for v in (-0.01, 0.01) for h in (0.0, 0.03, 0.06)]
        hand = [grip + close * u + other * v + [0, 0, h] for u in np.linspace(-0.11, 0.11, 9) for v in (-0.035, 0.0, 0.035) for h in (0.08, 0.11, 0.14, 0.17)]
        pts = np.array(fingers + hand)
        best = 1.0
        for g, lo, hi in boxes:
            if g in own or hi[2] < grip[2] - 0.005:
                continue
            d = np.linalg.norm(np.maximum(np.maximum(lo - pts, pts - hi), 0.0), axis=1).min()
            best = min(best, float(d))
        return best

    def articulation(self, name: str):
        """(joint id, parent object) of an articulated region (a drawer's site) or fixture (a
        stove's knob, a microwave's door)."""
        e = self.e
        if name in e.object_sites_dict:
            site = e.object_sites_dict[name]
            joints = list(getattr(site, "joints", None) or [])
            parent = e.get_object(site.parent_name)
        else:
            parent = e.get_object(name)
            joints = list(getattr(parent, "joints", None) or []) if parent is not None else []
            # The object's own joints are named after it; its free joint is not an articulation.
            joints = [j for j in joints if self.m.jnt_type[self.m.joint(j).id] != 0]
        if not joints:
            raise ExpertFailure(f"{name!r} has no articulated joint")
        return self.m.joint(joints[0]).id, parent

    def joint_qpos(self, j: int) -> float:
        return float(self.d.qpos[self.m.jnt_qposadr[j]])

    def body_geoms(self, body: int) -> List[int]:
        return [g for g in range(self.m.ngeom) if self.m.geom_bodyid[g] == body and (self.m.geom_contype[g] or self.m.geom_conaffinity[g])]

    def contacts_robot_with(self, name: str) -> bool:
        geoms = set(self.subtree_geoms(self.body_of(name)))
        for i in range(self.d.ncon):
            c = self.d.contact[i]
            if (c.geom1 in geoms and c.geom2 in self.robot_geoms) or (c.geom2 in geoms and c.geom1 in self.robot_geoms):
                return True
        return False


# ---- the expert --------------------------------------------------------------------------------

class Expert:
    """Runs one episode of one task's goal; every control step goes through `self.step`."""

    def __init__(self, env, max_steps: int, on_step=None):
        self.env = env
        self.scene = Scene(env)
        self.max_steps = max_steps
        self.on_step = on_step
        self.steps = 0
        self.success = False
        self.grip = OPEN
        self.obs = None

    # -- control
    def step(self, action) -> bool:
        """Executes one action; True when the episode is over (success or budget)."""
        action = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        obs_before = self.obs
        self.obs, _, done, _ = self.env.step(action.tolist())
        self.steps += 1
        if self.on_step is not None:
            self.on_step(obs_before, action)
        self.success = bool(done) or bool(self.env.check_success())
        return self.success or self.steps >= self.max_steps

    def action_to(self, pos, yaw, grip, speed=1.0):
        p, r = self.scene.eef()
        a = np.zeros(7)
        a[:3] = np.clip((np.asarray(pos) - p) / POS_SCALE * 1.5, -speed, speed)
        err = mat_log((rot_z(yaw) @ R_DOWN) @ r.T)
        a[3:6] = np.clip(err / ROT_SCALE * 1.0, -1.0, 1.0)
        a[6] = grip
        return a

    def move(self, pos, yaw, grip=None, tol=0.008, max_steps=80, speed=1.0, stall=False) -> bool:
        """Servo the grip site to `pos` (and yaw); True when the episode ended meanwhile."""
        grip = self.grip if grip is None else grip
        self.grip = grip
        errs = []
        for _ in range(max_steps):
            p, _ = self.scene.eef()
            err = float(np.linalg.norm(np.asarray(pos) - p))
            if err < tol:
                return False
            # Blocked (`stall`: the fingers rest on something): go on from here.
            errs.append(err)
            if stall and len(errs) > 12 and errs[-12] - err < 0.002:
                return False
            if self.step(self.action_to(pos, yaw, grip, speed)):
                return True
        return False

    def hold(self, n, pos, yaw, grip) -> bool:
        self.grip = grip
        for _ in range(n):
            if self.step(self.action_to(pos, yaw, grip)):
                return True
        return False

    def current_yaw(self) -> float:
        _, r = self.scene.eef()
        x = r[:, 0]  # closing axis = (-sin yaw, cos yaw)
        return math.atan2(-x[0], x[1])

    # -- skills
    def grasp_plan(self, obj: str, attempt: int = 0):
        """(grip-site position, yaw) of a top-down grasp of `obj`; a regrasp (`attempt` > 0) of a
        rim takes it from another side."""
        s = self.scene
        lo, hi = s.aabb(obj)
        centre, half, short_angle = s.footprint(obj)
        height = hi[2] - lo[2]
        if half[0] > 0.045 and half[1] > 0.045:
            # A wide round object (bowl, plate, pot): pinch its rim on the side nearest the robot,
            # closing radially.
            # From the side with the most room for the hand (other objects, an open drawer),
            # the robot's side first; a regrasp takes the next best side.
            toward = s.body_pos("robot0_base")[:2] - centre
            base_angle = math.atan2(toward[1], toward[0])
            radius = min(half) - 0.012
            cands = []
            for k in (0, 1, -1, 2, -2):
                ang = base_angle + k * math.pi / 4
                d = np.array([math.cos(ang), math.sin(ang)])
                xy = centre + d * radius
                # The rim's height where the fingers go (a bowl resting on something tilts).
                near = [g for g in s.subtree_geoms(s.body_of(obj)) if np.linalg.norm(s.d.geom_xpos[g][:2] - xy) < 0.03]
                z = (max(s.geom_corners(g)[:, 2].max() for g in near) if near else hi[2]) - 0.012
                # Centre the fingers on the wall itself at that height (a wall made of boxes).
                wall = []
                for g in near:
                    c = s.geom_corners(g)
                    if c[:, 2].min() <= z <= c[:, 2].max():
                        wall.extend(((c[:, :2] - centre) @ d).tolist())
                if wall:
                    xy = centre + d * (min(wall) + max(wall)) / 2
                yaw = wrap_half_pi(ang - math.pi / 2)
                room = s.clearance(np.array([xy[0], xy[1], z]), yaw, exclude=obj)
                # The robot's side whenever the hand has 1.5 cm of room there.
                cands.append(((1.0 - 0.01 * abs(k)) if room >= 0.015 else room, xy, yaw, z))
            cands.sort(key=lambda c: -c[0])
            _, xy, yaw, z = cands[attempt % len(cands)]
        else:
            xy = centre
            yaw = wrap_half_pi(short_angle - math.pi / 2)
            z = max(hi[2] - 0.03, lo[2] + 0.018) if height > 0.045 else lo[2] + max(height * 0.5, 0.018)
        return np.array([xy[0], xy[1], z]), yaw

    def pick(self, obj: str, tries: int = 3) -> bool:
        """Grasps `obj` and lifts it a little; regrasps when it did not come up."""
        for attempt in range(tries):
            z0 = self.scene.aabb(obj)[0][2]
            if self.grasp(obj, attempt):
                return True
            p, _ = self.scene.eef()
            if self.move(p + [0, 0, 0.05], self.current_yaw(), CLOSE, tol=0.01, max_steps=25):
                return True
            if self.scene.aabb(obj)[0][2] > z0 + 0.02:
                return False
            p, _ = self.scene.eef()
            if self.hold(6, p, self.current_yaw(), OPEN) or self.move(p + [0, 0, 0.05], self.current_yaw(), OPEN, tol=0.01, max_steps=25):
                return True
        raise ExpertFailure(f"could not lift {obj!r} in {tries} grasps")

    def grasp(self, obj: str, attempt: int = 0) -> bool:
        grasp, yaw = self.grasp_plan(obj, attempt)
        p, _ = self.scene.eef()
        lo, hi = self.scene.aabb(obj)
        above = grasp + [0, 0, max(0.08, hi[2] - grasp[2] + 0.05)]
        safe = max(p[2], above[2])
        if self.move([p[0], p[1], safe], yaw, OPEN, tol=0.02):
            return True
        if self.move([above[0], above[1], safe], yaw, OPEN, tol=0.01):
            return True
        if self.move(above, yaw, OPEN, tol=0.01):
            return True
        if self.move(grasp, yaw, OPEN, tol=0.006, speed=0.6, stall=True):
            return True
        if self.hold(12, grasp, yaw, CLOSE):
            return True
        return False

    def carry_and_release(self, obj: str, target_xy, release_bottom_z, clear_z) -> bool:
        s = self.scene
        p, _ = s.eef()
        yaw = self.current_yaw()
        lo, _ = s.aabb(obj)
        obj_xy = s.body_pos(obj)[:2]
        offset = obj_xy - p[:2]
        below = p[2] - lo[2]  # grip site height above the object's bottom
        carry_z = max(clear_z + below, p[2] + 0.05)
        if self.move([p[0], p[1], carry_z], yaw, CLOSE, tol=0.02, max_steps=60):
            return True
        goal_xy = np.asarray(target_xy) - offset
        if self.move([goal_xy[0], goal_xy[1], carry_z], yaw, CLOSE, tol=0.01, max_steps=100):
            return True
        # Correct for the object's swing once above the target.
        p, _ = s.eef()
        goal_xy = np.asarray(target_xy) - (s.body_pos(obj)[:2] - p[:2])
        rel_z = release_bottom_z + below
        if self.move([goal_xy[0], goal_xy[1], rel_z], yaw, CLOSE, tol=0.01, max_steps=80, speed=0.6):
            return True
        p, _ = s.eef()
        if self.hold(10, p, yaw, OPEN):
            return True
        return self.move([p[0], p[1], p[2] + 0.08], yaw, OPEN, tol=0.02, max_steps=40)

    def place_target(self, target: str, carried: Optional[str] = None):
        """(xy, surface z) where `target` (object, fixture or region site) receives `carried`: on a
        region, the spot farthest from the objects already in it (two moka pots on one burner)."""
        s = self.scene
        if target in s.e.object_sites_dict:
            site = s.e.object_sites_dict[target]
            pos = s.site_pos(target)
            parent = getattr(site, "parent_name", None)
            top = pos[2]
            if parent is not None and parent in s.e.objects_dict and "contain" in target:
                # A container: drop from just above its rim.
                top = s.aabb(parent)[1][2]
            elif getattr(site, "joints", None):
                # A drawer's region: from just above the drawer's walls.
                j, _ = s.articulation(target)
                geoms = s.body_geoms(s.m.jnt_bodyid[j])
                top = max(s.geom_corners(g)[:, 2].max() for g in geoms)
            xy = pos[:2]
            size = np.asarray(getattr(site, "size", [0, 0, 0]), dtype=np.float64)
            others = [s.body_pos(n)[:2] for n in s.e.objects_dict if n != carried and n != parent
                      and np.all(np.abs(s.body_pos(n)[:2] - pos[:2]) < size[:2] + 0.03)]
            if others and size[0] > 0.03 and size[1] > 0.03:
                spots = [pos[:2] + np.array([dx, dy]) * (size[:2] - 0.02) for dx in (-1, 0, 1) for dy in (-1, 0, 1)]
                xy = max(spots, key=lambda q: min(np.linalg.norm(q - o) for o in others))
            return xy, top
        lo, hi = s.aabb(target)
        return s.body_pos(target)[:2], hi[2]

    def is_flat_wide(self, obj: str) -> bool:
        lo, hi = self.scene.aabb(obj)
        _, half, _ = self.scene.footprint(obj)
        return hi[2] - lo[2] < 0.035 and min(half) > 0.06

    def push(self, obj: str, target: str) -> bool:
        """Slides a flat, wide object (a plate) over the table onto a table region, pushing its rim
        with the closed fingertips."""
        s = self.scene
        goal = s.site_pos(target)[:2]
        lo, hi = s.aabb(obj)
        z = lo[2] + 0.015  # fingertips a few mm above the table, below the rim
        p, _ = s.eef()
        for _ in range(4):
            c = s.body_pos(obj)[:2]
            d = goal - c
            dist = float(np.linalg.norm(d))
            if dist < 0.01 or self.success:
                break
            u = d / dist
            _, half, _ = s.footprint(obj)
            behind = c - u * (max(half) + 0.025)
            yaw = wrap_half_pi(math.atan2(u[1], u[0]))  # fingers side by side across the push
            if self.move([p[0], p[1], max(p[2], hi[2] + 0.08)], yaw, CLOSE, tol=0.03, max_steps=40):
                return True
            if self.move([behind[0], behind[1], hi[2] + 0.08], yaw, CLOSE, tol=0.015, max_steps=80):
                return True
            if self.move([behind[0], behind[1], z], yaw, CLOSE, tol=0.01, max_steps=40, speed=0.6, stall=True):
                return True
            end = behind + u * (dist + 0.005)
            for _ in range(60):
                c = s.body_pos(obj)[:2]
                if float(np.linalg.norm(goal - c)) < 0.01 or (goal - c) @ u < 0:
                    break
                if self.step(self.action_to([end[0], end[1], z], yaw, CLOSE, speed=0.5)):
                    return True
            p, _ = s.eef()
            if self.move([p[0], p[1], hi[2] + 0.08], yaw, CLOSE, tol=0.02, max_steps=30):
                return True
            p, _ = s.eef()
        return False

    def pick_place(self, obj: str, target: str) -> bool:
        s = self.scene
        if self.is_flat_wide(obj) and target in s.e.object_sites_dict and not getattr(s.e.object_sites_dict[target], "parent_name", None):
            return self.push(obj, target)
        if self.pick(obj):
            return True
        xy, top = self.place_target(target, obj)
        _, ohi = self.scene.aabb(obj)
        clear = max(top, self.tallest_between()) + 0.06
        return self.carry_and_release(obj, xy, top + 0.015, clear)

    def tallest_between(self) -> float:
        """The highest point of every object the carried one may pass over (all objects)."""
        s = self.scene
        z = 0.0
        for name in s.e.objects_dict:
            try:
                z = max(z, s.aabb(name)[1][2])
            except ExpertFailure:
                pass
        return z

    # -- articulated fixtures
    def drawer(self, region: str, want_open: bool) -> bool:
        """Opens (pulls by the handle) or closes (pushes the front) the drawer of `region`."""
        s = self.scene
        j, parent = s.articulation(region)
        if s.m.jnt_type[j] != 2:
            raise ExpertFailure(f"{region!r}: joint {s.m.joint(j).name} is not a slide joint (a door, not a drawer)")
        props = parent.object_properties["articulation"]
        open_q = float(np.mean(props["default_open_ranges"]))
        axis = s.d.xaxis[j].copy()
        open_dir = axis * math.copysign(1.0, open_q)  # where the drawer moves when it opens
        body = s.m.jnt_bodyid[j]
        geoms = s.body_geoms(body)
        if not geoms:
            raise ExpertFailure(f"{region!r}: the drawer body has no collision geoms")
        centres = [s.geom_corners(g).mean(0) for g in geoms]
        handle = geoms[int(np.argmax([c @ open_dir for c in centres]))]
        if want_open:
            return self.pull_handle(j, handle, open_dir, open_q)
        return self.push_closed(j, body, open_dir, parent)

    def pull_handle(self, j, handle, open_dir, open_q) -> bool:
        s = self.scene
        # Gripper horizontal, pointing against the opening direction, fingers closing vertically.
        zc = -open_dir / np.linalg.norm(open_dir)
        x = np.array([0.0, 0.0, 1.0])
        rot = np.stack([x, np.cross(zc, x), zc], axis=1)
        c = s.geom_corners(handle).mean(0)
        p, _ = s.eef()
        stand = c + open_dir * 0.12
        lift = max(p[2], c[2] + 0.05)
        if self.move_r([p[0], p[1], lift], rot, OPEN, tol=0.03, max_steps=50):
            return True
        if self.move_r([stand[0], stand[1], lift], rot, OPEN, tol=0.02, max_steps=80):
            return True
        if self.move_r(stand, rot, OPEN, tol=0.01, max_steps=60):
            return True
        c = s.geom_corners(handle).mean(0)
        if self.move_r(c - zc * 0.005, rot, OPEN, tol=0.006, max_steps=60, speed=0.5):
            return True
        if self.hold_r(12, c - zc * 0.005, rot, CLOSE):
            return True
        for _ in range(6):
            if abs(s.joint_qpos(j) - open_q) < 0.01 or (open_q < 0 and s.joint_qpos(j) < open_q) or (open_q > 0 and s.joint_qpos(j) > open_q):
                break
            p, _ = s.eef()
            if self.move_r(p + open_dir * 0.06, rot, CLOSE, tol=0.01, max_steps=25, speed=0.5):
                return True
        p, _ = s.eef()
        if self.hold_r(8, p, rot, OPEN):
            return True
        # Back off and up before turning the gripper down again, so that it does not push the drawer shut.
        if self.move_r(p + open_dir * 0.06, rot, OPEN, tol=0.02, max_steps=25):
            return True
        p, _ = s.eef()
        return self.move_r(p + [0, 0, 0.12], rot, OPEN, tol=0.02, max_steps=30)

    def push_closed(self, j, body, open_dir, parent) -> bool:
        s = self.scene
        geoms = s.body_geoms(body)
        pts = np.concatenate([s.geom_corners(g) for g in geoms])
        front = pts[np.argmax(pts @ open_dir)]
        lo, hi = pts.min(0), pts.max(0)
        centre = (lo + hi) / 2
        yaw = wrap_half_pi(math.atan2(open_dir[1], open_dir[0]))
        # Fingertips (closed) against the middle of the front, pushing against the opening direction.
        contact = np.array([centre[0], centre[1], centre[2]]) + open_dir * ((front - centre) @ open_dir + 0.04)
        contact[2] = centre[2] + 0.01
        p, _ = s.eef()
        high = max(p[2], hi[2] + 0.08)
        if self.move([p[0], p[1], high], yaw, CLOSE, tol=0.03, max_steps=50):
            return True
        if self.move([contact[0], contact[1], high], yaw, CLOSE, tol=0.015, max_steps=80):
            return True
        if self.move(contact, yaw, CLOSE, tol=0.01, max_steps=60):
            return True
        for _ in range(8):
            if s.joint_qpos(j) * math.copysign(1.0, float(np.mean(parent.object_properties["articulation"]["default_open_ranges"]))) < 0.003:
                break
            p, _ = s.eef()
            if self.move(p - open_dir * 0.05, yaw, CLOSE, tol=0.01, max_steps=20, speed=0.6):
                return True
        p, _ = s.eef()
        return self.move(p + open_dir * 0.05 + [0, 0, 0.05], yaw, CLOSE, tol=0.02, max_steps=30)

    def turn_knob(self, fixture: str, on: bool, tries: int = 3) -> bool:
        """Turns a stove's knob (a hinge about z) by pushing the end of its lever sideways; when
        the fingers slip off the lever, it starts again behind the lever where it now is."""
        s = self.scene
        j, parent = s.articulation(fixture)
        if s.m.jnt_type[j] != 3:
            raise ExpertFailure(f"{fixture!r}: joint {s.m.joint(j).name} is not a hinge")
        props = parent.object_properties["articulation"]
        rng = props["default_turnon_ranges"] if on else props["default_turnoff_ranges"]
        target = float(np.mean(rng))
        done = (lambda q: q >= min(rng)) if on else (lambda q: q < max(rng))
        body = s.m.jnt_bodyid[j]
        axis = s.d.xaxis[j].copy()
        pivot = s.d.xanchor[j].copy()
        base = s.body_pos("robot0_base")
        for _ in range(tries):
            if done(s.joint_qpos(j)) or self.success:
                return False
            pts = np.concatenate([s.geom_corners(g) for g in s.body_geoms(body)])
            rel = pts - pivot
            rel -= np.outer(rel @ axis, axis)
            # The lever's far end on the robot's side, where it points now.
            cand = np.argsort(-np.linalg.norm(rel, axis=1))[:8]
            arm = rel[min(cand, key=lambda i: np.linalg.norm(pts[i][:2] - base[:2]))]
            arm_hat = arm / np.linalg.norm(arm)
            radius = np.linalg.norm(arm) * 0.7
            sign = 1.0 if target > s.joint_qpos(j) else -1.0
            top = pts[:, 2].max()
            # Low on the lever: pushed near its top, the fingers ride over it.
            z = max(top - 0.03, pts[:, 2].min() + 0.015)
            q0 = s.joint_qpos(j)

            def point(angle, off):
                r = rot_axis(axis, angle) @ arm_hat * radius
                tangent = np.cross(axis, r) / (np.linalg.norm(r) + 1e-9) * sign
                return pivot + r - tangent * off

            start = point(0.0, 0.03)
            p, _ = s.eef()
            if self.move([p[0], p[1], max(p[2], top + 0.06)], 0.0, CLOSE, tol=0.03, max_steps=50):
                return True
            if self.move([start[0], start[1], top + 0.06], 0.0, CLOSE, tol=0.01, max_steps=80):
                return True
            if self.move([start[0], start[1], z], 0.0, CLOSE, tol=0.008, max_steps=40, speed=0.6, stall=True):
                return True
            best = q0
            for _ in range(60):
                q = s.joint_qpos(j)
                best = max(best, q) if sign > 0 else min(best, q)
                if done(q) or (best - q) * sign > 0.05:  # done, or slipped off and springing back
                    break
                nxt = point(q - q0 + sign * 0.4, 0.0)
                if self.step(self.action_to([nxt[0], nxt[1], z], 0.0, CLOSE, speed=1.0)):
                    return True
            p, _ = s.eef()
            if self.move([p[0], p[1], top + 0.06], 0.0, CLOSE, tol=0.02, max_steps=30):
                return True
        return False

    def move_r(self, pos, rot, grip, tol=0.008, max_steps=80, speed=1.0) -> bool:
        """`move` with a full target orientation."""
        self.grip = grip
        for _ in range(max_steps):
            p, _ = self.scene.eef()
            if np.linalg.norm(np.asarray(pos) - p) < tol:
                return False
            if self.step(self.action_rot(pos, rot, grip, speed)):
                return True
        return False

    def hold_r(self, n, pos, rot, grip) -> bool:
        self.grip = grip
        for _ in range(n):
            if self.step(self.action_rot(pos, rot, grip)):
                return True
        return False

    def action_rot(self, pos, rot, grip, speed=1.0):
        p, r = self.scene.eef()
        a = np.zeros(7)
        a[:3] = np.clip((np.asarray(pos) - p) / POS_SCALE * 1.5, -speed, speed)
        a[3:6] = np.clip(mat_log(rot @ r.T) / ROT_SCALE, -1.0, 1.0)
        a[6] = grip
        return a

    def needs_open(self, region: str) -> bool:
        s = self.scene
        site = s.e.object_sites_dict.get(region)
        if site is None or not getattr(site, "joints", None):
            return False
        return not s.e.object_states_dict[region].is_open()

    def run(self, obs) -> bool:
        self.obs = obs
        goals = [[x.lower() if i == 0 else x for i, x in enumerate(g)] for g in self.scene.e.parsed_problem["goal_state"]]
        # Open first, then place, then close / switch: a drawer must be open to put something in it,
        # and closing or turning on comes after the placing (libero_10's two-step tasks).
        rank = {"open": 0, "on": 1, "in": 1, "close": 2, "turnon": 2, "turnoff": 2}
        for g in goals:
            if g[0] not in rank:
                raise ExpertFailure(f"predicate {g[0]!r} is not supported by the expert")
        plan = []
        for g in sorted(goals, key=lambda g: rank[g[0]]):
            if g[0] == "in" and self.needs_open(g[2]):
                plan.append(["open", g[2]])
            plan.append(g)
        for g in plan:
            pred = g[0]
            if self.success:
                break
            if pred in ("on", "in"):
                ended = self.pick_place(g[1], g[2])
            elif pred in ("open", "close"):
                ended = self.drawer(g[1], pred == "open")
            else:
                ended = self.turn_knob(g[1], pred == "turnon")
            if ended and self.success:
                break
            if self.steps >= self.max_steps:
                break
        # Let the scene settle: the goal may hold once the released object comes to rest.
        p, _ = self.scene.eef()
        while not self.success and self.steps < self.max_steps:
            self.hold(1, p, self.current_yaw(), self.grip)
        return self.success


# ---- initial states disjoint from the evaluation's -----------------------------------------------

def object_qpos(env) -> np.ndarray:
    """The free joints of every object (positions and quaternions) in the current sim state."""
    e = env.env
    m, d = e.sim.model._model, e.sim.data._data
    out = []
    for j in range(m.njnt):
        if m.jnt_type[j] == 0 and not m.joint(j).name.startswith(("robot0_", "gripper0_")):
            a = m.jnt_qposadr[j]
            out.append(d.qpos[a:a + 7].copy())
    return np.concatenate(out) if out else np.zeros(0)


def official_object_states(env, inits) -> List[np.ndarray]:
    states = []
    for s in inits:
        env.set_init_state(s)
        states.append(object_qpos(env))
    return states


def matches_official(q: np.ndarray, official: List[np.ndarray], tol_pos=1e-3, tol_quat=1e-2) -> bool:
    for o in official:
        if o.shape != q.shape:
            continue
        dq = np.abs(o - q).reshape(-1, 7)
        if np.all(dq[:, :3] < tol_pos) and np.all(np.minimum(dq[:, 3:], np.abs(o.reshape(-1, 7)[:, 3:] + q.reshape(-1, 7)[:, 3:])) < tol_quat):
            return True
    return False


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task-suite", default="libero_object")
    p.add_argument("--tasks", help="task ids, e.g. 0,3 or 0-9 (default all)")
    p.add_argument("--episodes", type=int, default=10, help="attempts per task (with --record: successes wanted per task)")
    p.add_argument("--max-attempts", type=int, default=None, help="with --record: give up on a task after this many attempts (default 2 x --episodes)")
    p.add_argument("--seed-base", type=int, default=100000)
    p.add_argument("--from-official-init", action="store_true", help="start from the official init states 0..N-1 (measuring only)")
    p.add_argument("--steps", type=int, default=None, help="step budget (default: the suite's)")
    p.add_argument("--camera-size", type=int, default=None, help="render both cameras (needed with --record); default: no rendering")
    p.add_argument("--record", help="LeRobot v3.0 dataset folder to write the successful episodes to")
    p.add_argument("--fps", type=int, default=10, help="fps the dataset declares (default 10, as LeRobot's LIBERO datasets; one frame per 20 Hz control step, as there)")
    p.add_argument("--gripper", choices=("open1", "env"), default="open1",
                   help="recorded gripper action: open1 = 1 open / 0 closed (what the evaluation client decodes), env = -1 open / +1 closed")
    p.add_argument("--out", help="JSON file of every attempt")
    args = p.parse_args()
    try:
        suite = le.get_suite(args.task_suite)
        task_ids = le.parse_ids(args.tasks, suite.n_tasks, "task")
    except le.UsageError as e:
        p.error(str(e))
    if args.episodes <= 0:
        p.error("--episodes must be positive")
    if args.record and args.camera_size is None:
        p.error("--record needs --camera-size (the dataset's images)")
    if args.record and args.from_official_init:
        p.error("--record from the official init states would train on the evaluation's starts: refused")
    max_steps = args.steps if args.steps is not None else le.MAX_STEPS[args.task_suite]
    writer = None
    if args.record:
        from lerobot_writer import LeRobotWriter

        writer = LeRobotWriter(args.record, fps=args.fps, image_size=args.camera_size, robot_type="panda", gripper=args.gripper)
    attempts = []
    t_all = time.time()
    for t in task_ids:
        task = suite.get_task(t)
        env = le.make_env(task, args.camera_size)
        inits = suite.get_task_init_states(t)
        official = None if args.from_official_init else official_object_states(env, inits)
        wanted = args.episodes
        limit = wanted if not args.record else (args.max_attempts or 2 * wanted)
        k, ok, skipped = 0, 0, 0
        while k < limit and (not args.record or ok < wanted):
            t0 = time.time()
            if args.from_official_init:
                if k >= len(inits):
                    break
                env.reset()
                obs = env.set_init_state(inits[k])
                start = {"init_state_id": k}
            else:
                seed = args.seed_base + 1000 * t + k + skipped
                env.seed(seed)
                obs = env.reset()
                if matches_official(object_qpos(env), official):
                    skipped += 1
                    continue
                start = {"seed": seed}
            for _ in range(le.SETTLE_STEPS):
                obs, _, _, _ = env.step(le.DUMMY_ACTION)
            frames = []

            def on_step(o, a):
                if writer is not None:
                    act = a.astype(np.float32)
                    if args.gripper == "open1":
                        act[6] = 1.0 if a[6] < 0 else 0.0
                    frames.append((le.upright(o["agentview_image"]), le.upright(o["robot0_eye_in_hand_image"]), le.state8(o), act))

            ex = Expert(env, max_steps, on_step)
            try:
                success = ex.run(obs)
                note = None
            except ExpertFailure as e:
                success, note = False, str(e)
            rec = {"task_id": t, **start, "success": success, "steps": ex.steps, "wall_s": round(time.time() - t0, 2)}
            if note:
                rec["note"] = note
            attempts.append(rec)
            if success and writer is not None:
                writer.add_episode(frames, task.language)
            ok += int(success)
            k += 1
            print(json.dumps(rec), flush=True)
            if note and "not supported" in note:
                break
        n = sum(1 for a in attempts if a["task_id"] == t)
        lo, hi = le.wilson95(ok, n)
        print(f"task {t} ({task.language}): {ok}/{n} successes (95% CI {lo:.2f}-{hi:.2f}); {skipped} drawn states equal to an official one skipped", flush=True)
        env.close()
    if writer is not None:
        writer.finalize()
        print(f"dataset: {args.record} ({writer.total_episodes} episodes, {writer.total_frames} frames)")
    summary = {"suite": args.task_suite, "from_official_init": args.from_official_init, "seed_base": args.seed_base, "max_steps": max_steps,
               "per_task": {}, "attempts": attempts, "wall_s": round(time.time() - t_all, 1)}
    for t in task_ids:
        a = [x for x in attempts if x["task_id"] == t]
        k = sum(int(x["success"]) for x in a)
        summary["per_task"][str(t)] = {"successes": k, "attempts": len(a), "ci95": le.wilson95(k, len(a))}
    if args.out:
        le.write_json_atomic(args.out, summary)


if __name__ == "__main__":
    main()
