"""The named mission sets: disjoint, the trainer's (its missions module reads uavdc/missions.py),
and flown exactly by ``uavdc.evaluate(..., mission_set=...)`` on an env and on groups, with or
without autoreset."""

from __future__ import annotations

import pytest

import uavdc


def test_the_sets_are_disjoint_and_named():
    sets = list(uavdc.MISSION_SETS.values())
    assert [s.name for s in sets] == ["paper", "validation", "test"]
    seeds = [set(s.seeds) for s in sets]
    for i, a in enumerate(seeds):
        for b in seeds[i + 1 :]:
            assert not a & b
    assert uavdc.mission_set("paper").seeds[0] == 1_000_000 and len(uavdc.mission_set("test").seeds) >= 100
    with pytest.raises(ValueError, match="unknown set 'tests'.*paper, validation, test"):
        uavdc.mission_set("tests")


def test_evaluate_flies_a_sets_missions_on_an_env_and_on_groups(address):
    paper = uavdc.mission_set("paper").seeds
    env = uavdc.UavdcEnv(address=address, num_nodes=5, max_steps=40)
    try:
        greedy = uavdc.GreedyNearestPolicy(env.describe())
        one = uavdc.evaluate(env, greedy, mission_set="paper")
        with pytest.raises(ValueError, match="pass no episodes or seed"):
            uavdc.evaluate(env, greedy, episodes=3, mission_set="paper")
        with pytest.raises(ValueError, match="unknown set"):
            uavdc.evaluate(env, greedy, mission_set="holdout")
    finally:
        env.close()
    assert [m["seed"] for m in one] == paper
    strip = [{k: v for k, v in m.items() if k != "lane"} for m in one]
    # Lanes fly episodes i, i + n, ...: the same missions, the same results, in seed order.
    for autoreset in (True, False):
        with uavdc.Client(address) as c, c.create_group(
            num_lanes=4, num_nodes=5, max_steps=40, autoreset=autoreset
        ) as g:
            ms = uavdc.evaluate(g, uavdc.GreedyNearestPolicy(g.describe()), mission_set="paper", vectorized=True)
        assert [m["seed"] for m in ms] == paper, autoreset
        assert [m["lane"] for m in ms[:5]] == [0, 1, 2, 3, 0]
        assert [{k: v for k, v in m.items() if k != "lane"} for m in ms] == strip, autoreset
