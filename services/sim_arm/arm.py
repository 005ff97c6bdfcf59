"""The arm: trajectories checked against the limits and run on the position servos, the collision reflex,
and stop requests. A mixin of `Simulator` (it uses the model, the data and the index arrays the
simulator builds)."""

from __future__ import annotations

import math

import mujoco
import numpy as np

from schemas.arm import SETTLE_MAX_S, SETTLED_RAD, SETTLED_SPEED, Contact, ExecuteReply, JointTrajectory
from services.sim_arm.errors import SimError
from sonrt.robot_model import ARM_JOINTS, ROBOT_LIMITS
from sonrt.samples import SampleError, checked_samples, interpolate

# The collision reflex: the arm stops where it is once a joint lags its command by this much, as a
# Panda stops when the external torque passes its threshold (the stiff servos' lag is that torque).
# Free motion, carrying a book included, lags at most 0.003 rad; a held book pushing into another
# lags 0.07-0.26 rad before it would have reached its goal.
REFLEX_TRACKING_ERROR = 0.02  # rad
REFLEX_HOLD_S = 0.2  # the arm holds still this long after a reflex stop before it reports
# A held book is carried clear of everything, so a sideways push on it (a Panda's Cartesian collision
# threshold on the hand) means it has met something: stop before shoving it along. Below a standing
# book's sliding friction on its board (0.6 * 0.35 kg * g = 2 N); the board's support at the start of
# a lift pushes up, not sideways, and does not count.
REFLEX_HELD_PUSH_N = 1.0


class ArmMotion:
    def request_stop(self, reason: str) -> bool:
        """Stop the trajectory in flight (thread-safe); False when none is running."""
        if not self._executing:
            return False
        self._stop_requested = reason
        return True

    def refusal(self, traj: JointTrajectory) -> ExecuteReply | None:
        """The contract's refusal of `traj`, checked off the physics thread against where the arm is now (a
        read between steps: the arm moves 2 ms of its motion at most meanwhile, and `execute` checks again
        on the thread): the service answers it before it takes the arm, so that a refused request never
        makes the arm busy for a valid one."""
        try:
            self._checked_samples(traj, self._arm_q())
        except SimError as exc:
            return self._execute_reply(False, 0.0, 0.0, [], str(exc))
        return None

    def execute(self, traj: JointTrajectory) -> ExecuteReply:
        self._stop_requested = None  # a stop asked for before this trajectory began is not for it
        self._executing = True
        try:
            return self._execute(traj)
        finally:
            self._executing = False

    def _execute(self, traj: JointTrajectory) -> ExecuteReply:
        q_now = self._arm_q()
        try:
            times, q_samples, dq_samples = self._checked_samples(traj, q_now)
        except SimError as exc:
            return self._execute_reply(False, 0.0, 0.0, [], str(exc))
        held = self.held_book() if traj.grasped_book_allowed else None
        held_geom = self._book_geom[held] if held is not None else None
        contacts: dict[tuple[str, str], Contact] = {}
        dt = self.model.opt.timestep
        start = self.sim_time
        max_error = 0.0
        step_times = np.minimum(np.arange(1, int(math.ceil(times[-1] / dt)) + 1) * dt, times[-1])
        q_des, dq_des = interpolate(times, q_samples, dq_samples, step_times)
        targets = q_des + self._feedforward * dq_des
        for k in range(len(step_times)):
            self.data.ctrl[self._arm_act] = targets[k]
            self.step()
            lag = np.abs(q_des[k] - self.data.qpos[self._arm_qpos])
            max_error = max(max_error, float(np.max(lag)))
            self._record_contacts(contacts, held)
            self._advance_slip()
            push = self._held_push(held_geom) if held_geom is not None else 0.0
            if max_error > REFLEX_TRACKING_ERROR or push > REFLEX_HELD_PUSH_N or self._stop_requested is not None:
                return self._reflex_stop(start, step_times[k], lag, push, contacts, held)
        final = q_samples[-1]
        self.data.ctrl[self._arm_act] = final
        settle_deadline = self.sim_time + SETTLE_MAX_S
        while self.sim_time < settle_deadline and not self._settled(final):
            self.step()
            self._record_contacts(contacts, held)
            self._advance_slip()
        return self._execute_reply(True, self.sim_time - start, max_error, list(contacts.values()), None)

    def _settled(self, final: np.ndarray) -> bool:
        """The contract's settled: every joint near the last sample and slow."""
        near = np.max(np.abs(self._arm_q() - final)) <= SETTLED_RAD
        return bool(near and np.max(np.abs(self.data.qvel[self._arm_qvel])) <= SETTLED_SPEED)

    def _held_push(self, geom: int) -> float:
        """The largest horizontal normal force [N] on the held book from anything but the robot: being
        pushed against something. Friction is left out: a book dragged along its board is not a collision."""
        ncon = self.data.ncon
        pairs = self.data.contact.geom[:ncon]
        mine = (pairs[:, 0] == geom) | (pairs[:, 1] == geom)
        others = np.where(pairs[:, 0] == geom, pairs[:, 1], pairs[:, 0])
        strongest = 0.0
        for i in np.flatnonzero(mine & ~self._robot_geom[others]):
            mujoco.mj_contactForce(self.model, self.data, int(i), self._wrench)
            normal = self.data.contact.frame[i][:3]  # the contact frame's first axis, in world coordinates
            strongest = max(strongest, abs(float(self._wrench[0])) * float(np.hypot(normal[0], normal[1])))
        return strongest

    def _reflex_stop(
        self,
        start: float,
        t: float,
        lag: np.ndarray,
        push: float,
        contacts: dict[tuple[str, str], Contact],
        held: str | None,
    ) -> ExecuteReply:
        """Stop where the arm is and hold there: the rest of the trajectory is dropped. The reply says why:
        the collision reflex (a joint's lag, a push on the held book) or a stop request."""
        joint = int(np.argmax(lag))
        if push > REFLEX_HELD_PUSH_N:
            cause = f"stopped by the collision reflex at t={t:.2f}s: the held book was pushed sideways with {push:.1f} N (limit {REFLEX_HELD_PUSH_N:g} N)"
        elif lag[joint] > REFLEX_TRACKING_ERROR:
            cause = f"stopped by the collision reflex at t={t:.2f}s: {ARM_JOINTS[joint]} lagged its command by {lag[joint]:.3f} rad (limit {REFLEX_TRACKING_ERROR:g})"
        else:
            cause = f"stopped on request at t={t:.2f}s: {self._stop_requested}"
        self.data.ctrl[self._arm_act] = self._arm_q()
        for _ in range(self._steps(REFLEX_HOLD_S)):
            self.step()
            self._record_contacts(contacts, held)
            self._advance_slip()
        touched = [f"{c.robot_part}-{c.other}" for c in contacts.values()]
        if held is not None:
            touched += [
                f"{held} (held)-{self._geom_label(g)}"
                for g in self._touching(self._book_geom[held])
                if not self._robot_geom[g]
            ]
        touched = ", ".join(dict.fromkeys(touched))
        message = f"{cause}{'; touching: ' + touched if touched else ''}"
        return self._execute_reply(
            False, self.sim_time - start, float(np.max(lag)), list(contacts.values()), message, stopped=True
        )

    def _touching(self, geom: int) -> list[int]:
        """The geoms `geom` is in contact with now."""
        return [int(b if a == geom else a) for a, b in self.data.contact.geom[: self.data.ncon] if geom in (a, b)]

    def _geom_label(self, geom: int) -> str:
        """A book by its id, a robot geom by its body, anything else by its geom name."""
        if geom in self._geom_book:
            return self._geom_book[geom]
        if self._robot_geom[geom]:
            return self._body_names[self.model.geom_bodyid[geom]]
        return self._geom_names[geom] or f"geom{geom}"

    def _execute_reply(
        self,
        ok: bool,
        duration: float,
        error: float,
        contacts: list[Contact],
        message: str | None,
        stopped: bool = False,
    ) -> ExecuteReply:
        self._motions.add(error, contacts)
        return ExecuteReply(
            ok=ok,
            duration_s=duration,
            max_tracking_error=error,
            final_q=self._arm_q().tolist(),
            contacts=contacts,
            stopped=stopped,
            error=message,
        )

    def _checked_samples(
        self, traj: JointTrajectory, q_now: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        try:
            return checked_samples(traj, q_now, ROBOT_LIMITS[self.cell.robot], ARM_JOINTS)
        except SampleError as exc:
            raise SimError(str(exc)) from exc

    def _record_contacts(self, contacts: dict[tuple[str, str], Contact], held: str | None) -> None:
        ncon = self.data.ncon
        if ncon == 0:
            return
        pairs = self.data.contact.geom[:ncon]
        hits = self._reportable[pairs[:, 0], pairs[:, 1]]
        if not hits.any():  # the common case, checked every step: keep it to one lookup
            return
        for g1, g2 in pairs[hits]:
            part, other = (g1, g2) if self._robot_geom[g1] else (g2, g1)
            if held is not None and self._geom_book.get(other) == held:
                continue  # the book the hand holds
            other_name = self._geom_book.get(other) or self._geom_names[other]
            key = (self._body_names[self.model.geom_bodyid[part]], other_name)
            if key not in contacts:
                contacts[key] = Contact(robot_part=key[0], other=key[1], sim_time=self.sim_time)
