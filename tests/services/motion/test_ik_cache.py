"""The kept IK candidates (services/motion/ik_cache.py, Planner._candidates): a pose asked again is a hit,
one 0.2 mm away a miss, and a plan from the cache is the plan without it."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from services.motion.grasps import BookBox
from services.motion.ik_cache import IkCache, pose_key
from services.motion.primitives import Planner
from sonrt.config import load_cell_config


def test_poses_within_the_rounding_share_a_key_and_farther_ones_do_not():
    pose = pin.SE3(pin.rpy.rpyToMatrix(0.1, 0.2, 0.3), np.array([0.5, 0.1, 0.4]))
    near = pin.SE3(pose.rotation, pose.translation + [2e-5, 0, 0])
    far = pin.SE3(pose.rotation, pose.translation + [2e-4, 0, 0])
    turned = pin.SE3(pose.rotation @ pin.rpy.rpyToMatrix(0.002, 0, 0), pose.translation)
    assert pose_key(near) == pose_key(pose)
    assert pose_key(far) != pose_key(pose) and pose_key(turned) != pose_key(pose)


def test_the_least_recently_used_entry_goes_first_and_clear_drops_all():
    cache: IkCache[int] = IkCache(entries=2)
    assert [cache.get(k, lambda k=k: k * 10) for k in (1, 2, 1, 3)] == [10, 20, 10, 30]
    assert (cache.hits, cache.misses) == (1, 3)
    assert cache.get(2, lambda: -1) == -1  # 2 was the least recent when 3 came
    cache.clear()
    assert cache.get(1, lambda: -2) == -2 and cache.hit_rate == 1 / 6


def test_a_place_planned_again_comes_from_the_cache_and_is_the_same_plan():
    cell = load_cell_config()
    book = BookBox.of(cell.books[0])
    home = np.array(cell.poses.home)
    kept, fresh = Planner(cell), Planner(cell)
    first = kept.place(home, 4, book, {})
    again = kept.place(home, 4, book, {})
    assert (kept.ik_cache.hits, kept.ik_cache.misses) == (1, 1)
    fresh.ik_cache = IkCache(entries=0)  # keeps nothing
    for plan in (again, fresh.place(home, 4, book, {})):
        assert len(plan.trajectories) == len(first.trajectories)
        for a, b in zip(plan.trajectories, first.trajectories):
            assert np.array_equal(a.q, b.q)
