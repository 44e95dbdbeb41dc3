"""The standard-API views over the batched core: PettingZoo ParallelEnv, Gymnasium Env, native VectorEnv."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test.parallel_test import parallel_api_test

import skylane
from skylane.config import ConfigError, SkylaneConfig, with_overrides
from skylane.env.core import AerialHighwayCore, check_actions
from skylane.env.gym import AerialHighwayEnv, AerialHighwayVectorEnv
from skylane.env.parallel import AerialHighwayParallelEnv, resolve_config

# Short episodes keep the suite fast; 8 slots are enough for collisions, handovers and the time limit.
SHORT = with_overrides(SkylaneConfig(), {"episode.duration": 8})
DIMS = (5, 5)  # (meta-actions, n_rf) of the default scenario


def random_actions(rng: np.random.Generator, n_envs: int, n_uavs: int, n_rf: int = 5) -> np.ndarray:
    a = np.empty((n_envs, n_uavs, 2), dtype=np.int64)
    a[..., 0] = rng.integers(0, 5, (n_envs, n_uavs))
    a[..., 1] = rng.integers(0, n_rf, (n_envs, n_uavs))
    return a


# -------------------------------------------------------------------------------------------------- config
def test_overrides_use_double_underscore_for_the_dotted_path():
    cfg = resolve_config(None, bs__n_bs=10, uavs__target_speed=20.0, seed=3)
    assert (cfg.bs.n_bs, cfg.uavs.target_speed, cfg.seed) == (10, 20.0, 3)
    assert cfg.association == SkylaneConfig().association  # untouched sections keep their defaults
    with pytest.raises(ConfigError, match=r"bs\.n_bs"):
        resolve_config(None, bs__n_bs=0)
    assert resolve_config({"bs": {"n_bs": 3}}, seed=4).bs.n_bs == 3  # a dict, as highway-env users write one
    with pytest.raises(TypeError, match="SkylaneConfig"):
        resolve_config(42)


def test_parallel_env_factory_applies_overrides_and_reads_toml(tmp_path):
    env = skylane.parallel_env(bs__n_bs=7, uavs__n_uavs=3)
    assert env.core.n_bs == 7
    assert env.possible_agents == ["uav_0", "uav_1", "uav_2"]
    path = tmp_path / "s.toml"
    path.write_text("[association]\nn_rf = 3\n")
    env = skylane.parallel_env(path)
    assert env.action_space("uav_0").nvec.tolist() == [5, 3]


# ---------------------------------------------------------------------------------------------- pettingzoo
def test_parallel_api_test_passes_without_warnings():
    env = AerialHighwayParallelEnv(SHORT)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the API test reports its findings as warnings
        parallel_api_test(env, num_cycles=20)


def test_parallel_spaces_rewards_and_infos():
    env = AerialHighwayParallelEnv(SHORT)
    obs, infos = env.reset(seed=4)
    core = env.core
    assert env.agents == [f"uav_{k}" for k in range(5)]
    space = env.observation_space("uav_2")
    assert space.dtype == np.float32 and space.shape == (core.obs_dim,)
    assert np.array_equal(space.low, core.obs_low) and np.array_equal(space.high, core.obs_high)
    assert env.action_space("uav_2").nvec.tolist() == [5, core.n_rf]
    assert infos["uav_0"]["serving_bs"] == -1  # nobody is attached before the first slot
    meta_mask, comm_mask = infos["uav_0"]["action_mask"]  # one mask per branch, as MultiDiscrete.sample takes
    assert meta_mask.dtype == comm_mask.dtype == np.int8
    assert meta_mask.shape == (5,) and comm_mask.shape == (core.n_rf,)

    actions = {a: np.array([1, 0]) for a in env.agents}  # IDLE, best-WR candidate
    obs, rewards, terms, truncs, infos = env.step(actions)
    assert not any(terms.values()) and not any(
        truncs.values()
    )  # 5 UAVs idling 10 m apart: no crash in slot 1
    for agent in env.possible_agents:
        info = infos[agent]
        assert set(info) == {"r_tran", "r_comm", "serving_bs", "handover", "action_mask"}
        # the reward is the learning target's sum of the two parts (Eq. 16), each in [0, 1]
        assert rewards[agent] == pytest.approx(info["r_tran"] + info["r_comm"])
        assert 0.0 <= info["r_tran"] <= 1.0 and 0.0 <= info["r_comm"] <= 1.0
        assert info["serving_bs"] == int(core.serving[0, int(agent[4:])])
        assert info["handover"] is False  # the first attachment is not a handover (docs/MODEL.md section 4)
        assert obs[agent] in env.observation_space(agent)
        mask = core.action_mask()[0, int(agent[4:])]
        assert np.array_equal(np.concatenate(info["action_mask"]), mask.astype(np.int8))


def test_parallel_action_mask_samples_only_allowed_candidates():
    # 5 BSs and n_rf 5: some UAVs see fewer than 5 candidates, so the candidate mask has zeros to respect
    env = AerialHighwayParallelEnv(with_overrides(SHORT, {"bs.n_bs": 5}))
    _, infos = env.reset(seed=2)
    partial = 0
    for _ in range(8):
        actions = {}
        for agent in env.agents:
            meta_mask, comm_mask = infos[agent]["action_mask"]
            partial += int(comm_mask.sum() < len(comm_mask))
            for _draw in range(20):
                a = env.action_space(agent).sample(mask=infos[agent]["action_mask"])
                assert meta_mask[a[0]] == 1 and (comm_mask[a[1]] == 1 or not comm_mask.any())
            actions[agent] = a
        _, _, _, _, infos = env.step(actions)
        if not env.agents:
            break
    assert partial > 0  # the check above was exercised on a partial candidate list


def _collision_config() -> SkylaneConfig:
    """Five UAVs packed on 2 lanes within 30 m: random meta-actions crash about 2 in 3 within 8 slots."""
    return with_overrides(SHORT, {"uavs.spawn_x_m": (300.0, 330.0), "highway.lanes_count": 2})


def test_parallel_agents_removed_when_terminated_and_all_truncated_at_the_limit():
    env = AerialHighwayParallelEnv(_collision_config())
    rng = np.random.default_rng(0)
    seen_termination = False
    for seed in range(6):
        env.reset(seed=seed)
        for _ in range(SHORT.episode.duration):
            flying = list(env.agents)
            actions = {a: np.array([rng.integers(5), rng.integers(5)]) for a in flying}
            obs, rewards, terms, truncs, infos = env.step(actions)
            assert set(obs) == set(rewards) == set(terms) == set(truncs) == set(infos) == set(flying)
            for a in flying:
                if terms[a]:
                    seen_termination = True
                    assert a not in env.agents
                    assert not truncs[a]
                    assert infos[a]["serving_bs"] == -1  # a collided UAV frees its BS
                    assert not obs[a].any()  # ... and is absent from the airspace: its observation is zeros
            if not env.agents:
                break
        # nobody survives the time limit: the last step truncated every survivor; the episode's metrics came
        assert not env.agents
        assert all("metrics" in info and "episode" not in info for info in infos.values())
    assert seen_termination, "no collision in 6 packed episodes: the termination path was not exercised"


def test_parallel_final_observation_is_not_the_next_episode():
    env = AerialHighwayParallelEnv(SHORT)
    core = AerialHighwayCore(SHORT)
    env.reset(seed=2)
    core.reset(seed=2)
    act = np.ones((1, 5, 2), dtype=np.int64)
    act[..., 1] = 0
    for _ in range(SHORT.episode.duration):
        obs, *_ = env.step({a: act[0, k] for k, a in enumerate(env.agents)})
        res = core.step(act)
    assert res.episode_done[0]
    # the core autoreset: its obs is a fresh episode's; the view hands out the true final observation
    assert not np.array_equal(res.obs, res.next_obs)
    for k in range(5):
        np.testing.assert_array_equal(obs[f"uav_{k}"], res.next_obs[0, k])
    # the next reset without a seed continues the generator exactly like the core's autoreset
    obs2, _ = env.reset()
    for k in range(5):
        np.testing.assert_array_equal(obs2[f"uav_{k}"], res.obs[0, k])


def test_same_seed_same_trajectories_across_core_and_views():
    """Two episodes (one autoreset) from seed 11: batched core (copy 0 of 3), PettingZoo and Gymnasium."""
    cfg = _collision_config()  # collisions make the comparison cover terminations
    core = AerialHighwayCore(cfg, n_envs=3)
    pz = AerialHighwayParallelEnv(cfg)
    single = AerialHighwayEnv(cfg)
    # the core seeds copy e from SeedSequence(seed).spawn(E)[e]: copy 0 of 3 has the stream of a lone copy
    core1 = AerialHighwayCore(cfg, n_envs=1)
    core.reset(seed=11)
    core1.reset(seed=11)
    pz.reset(seed=11)
    single.reset(seed=11)
    rng = np.random.default_rng(5)
    U, D = 5, core.obs_dim
    episodes = 0
    while episodes < 2:
        act = random_actions(rng, 1, U)
        flying = {a for a in pz.agents}
        obs, rew, terms, truncs, _ = pz.step({a: act[0, int(a[4:])] for a in flying})
        s_obs, s_rew, s_term, s_trunc, s_info = single.step(act[0].reshape(-1))
        res1 = core1.step(act)
        # the batched copies draw their own actions: only copy 0 must match
        res = core.step(np.concatenate([act, random_actions(rng, 2, U)]))
        assert res.episode_done[0] == res1.episode_done[0]
        np.testing.assert_array_equal(res.next_obs[0], res1.next_obs[0])
        np.testing.assert_array_equal(res.r_tran[0], res1.r_tran[0])
        np.testing.assert_array_equal(res.r_comm[0], res1.r_comm[0])
        for a in flying:
            k = int(a[4:])
            np.testing.assert_array_equal(obs[a], res.next_obs[0, k])
            assert rew[a] == float(res.r_tran[0, k]) + float(res.r_comm[0, k])
            assert terms[a] == res.terminated[0, k] and truncs[a] == res.truncated[0, k]
        np.testing.assert_array_equal(s_obs.reshape(U, D), res.next_obs[0])
        assert s_rew == pytest.approx(np.mean([rew[a] for a in flying]))  # the mean over the UAVs that flew
        np.testing.assert_array_equal(s_info["serving_bs"], res.serving[0])
        if res.episode_done[0]:
            episodes += 1
            assert s_term or s_trunc
            assert not pz.agents
            pz.reset()
            single.reset()


def test_parallel_bad_actions_raise_clear_errors():
    env = AerialHighwayParallelEnv(SHORT)
    env.reset(seed=0)
    good = {a: np.array([1, 0]) for a in env.agents}
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        env.step({**good, "uav_1": np.array([1, 0, 0])})
    with pytest.raises(ValueError, match="transport action 5 of UAV 2"):
        env.step({**good, "uav_2": np.array([5, 0])})
    with pytest.raises(ValueError, match="communication action -1 of UAV 0"):
        env.step({**good, "uav_0": np.array([1, -1])})
    with pytest.raises(ValueError, match="dtype float"):
        env.step({**good, "uav_0": np.array([1.0, 0.0])})
    with pytest.raises(ValueError, match="unknown"):
        env.step({**good, "uav_9": np.array([1, 0])})
    with pytest.raises(ValueError, match=r"no action for the flying agents \['uav_4'\]"):
        env.step({a: v for a, v in good.items() if a != "uav_4"})
    assert env.core.slot[0] == 0  # nothing was stepped by a rejected call


def test_parallel_action_for_a_dead_agent_is_rejected():
    env = AerialHighwayParallelEnv(_collision_config())
    rng = np.random.default_rng(1)
    for seed in range(10):
        env.reset(seed=seed)
        while env.agents:
            before = list(env.agents)
            _, _, terms, _, _ = env.step({a: np.array([rng.integers(5), 0]) for a in before})
            dead = [a for a in before if terms[a]]
            if dead and env.agents:
                actions = {a: np.array([1, 0]) for a in env.agents}
                with pytest.raises(ValueError, match=f"done: \\['{dead[0]}'"):
                    env.step({**actions, dead[0]: np.array([1, 0])})
                return
    pytest.fail("no collision with survivors in 10 packed episodes")


def _collided(env: AerialHighwayParallelEnv, rng: np.random.Generator) -> list[str]:
    """Step random transport actions until a UAV collides with others still flying: the collided agents."""
    for seed in range(10):
        env.reset(seed=seed)
        while env.agents:
            before = list(env.agents)
            pairs = {a: np.array([rng.integers(5), 0]) for a in before}
            actions = {a: int(p[0]) * env.core.n_rf for a, p in pairs.items()} if env.flat_actions else pairs
            _, _, terms, _, _ = env.step(actions)
            dead = [a for a in before if terms[a]]
            if dead and env.agents:
                return dead
    pytest.fail("no collision with survivors in 10 packed episodes")


@pytest.mark.parametrize("flat", [False, True])
def test_parallel_ignore_done_actions_drops_them_only_when_asked(flat):
    env = AerialHighwayParallelEnv(_collision_config(), ignore_done_actions=True, flat_actions=flat)
    rng = np.random.default_rng(1)
    dead = _collided(env, rng)
    idle = 1 * env.core.n_rf if flat else np.array([1, 0])
    slot = int(env.core.slot[0])
    obs, _, _, _, infos = env.step({a: idle for a in env.possible_agents})  # TorchRL's way: every agent
    assert int(env.core.slot[0]) == slot + 1 and not set(dead) & set(obs) and not set(dead) & set(infos)
    if env.agents:  # still a flying agent missing is an error, with the option too
        with pytest.raises(ValueError, match="no action for the flying agents"):
            env.step({a: idle for a in dead})
        with pytest.raises(ValueError, match="unknown"):
            env.step({**{a: idle for a in env.possible_agents}, "uav_9": idle})


def test_parallel_reset_infos_carry_the_step_infos_scalar_keys():
    """TorchRL builds its info spec from the reset infos: they hold every scalar key of the step infos."""
    for flat in (False, True):
        env = AerialHighwayParallelEnv(SHORT, flat_actions=flat, radio_info=True)
        _, reset_infos = env.reset(seed=2)
        idle = 1 * env.core.n_rf if flat else np.array([1, 0])
        _, _, _, _, infos = env.step({a: idle for a in env.agents})
        for agent in env.possible_agents:
            assert set(reset_infos[agent]) == set(infos[agent])
            assert (reset_infos[agent]["r_tran"], reset_infos[agent]["r_comm"]) == (0.0, 0.0)
            assert reset_infos[agent]["handover"] is False
        while env.agents:
            _, _, _, _, infos = env.step({a: idle for a in env.agents})
        # the nested metrics: the last step's only key beyond them
        assert all(set(info) - set(reset_infos[a]) == {"metrics"} for a, info in infos.items())


def test_parallel_flat_actions_are_the_pairs_with_the_joint_mask():
    pairs_env = AerialHighwayParallelEnv(SHORT)
    flat_env = AerialHighwayParallelEnv(SHORT, flat_actions=True, dict_obs=True)
    n_rf = flat_env.core.n_rf
    assert flat_env.action_space("uav_0") == gymnasium.spaces.Discrete(5 * n_rf)
    obs_p, info_p = pairs_env.reset(seed=5)
    obs_f, info_f = flat_env.reset(seed=5)
    while pairs_env.agents:
        for a in pairs_env.agents:
            meta, cand = info_p[a]["action_mask"]
            joint = info_f[a]["action_mask"]
            assert joint.dtype == np.int8 and joint.shape == (5 * n_rf,)
            np.testing.assert_array_equal(joint, np.outer(meta, cand).ravel())  # both parts allowed
            np.testing.assert_array_equal(obs_f[a]["action_mask"], joint)
            assert flat_env.observation_space(a).contains(obs_f[a])
        flat = {
            a: int(flat_env.action_space(a).sample(mask=info_f[a]["action_mask"])) for a in flat_env.agents
        }
        assert all(info_f[a]["action_mask"][v] == 1 for a, v in flat.items())  # the sample respects the mask
        pairs = {a: np.array(divmod(v, n_rf)) for a, v in flat.items()}
        obs_p, r_p, t_p, tr_p, info_p = pairs_env.step(pairs)
        obs_f, r_f, t_f, tr_f, info_f = flat_env.step({a: np.int64(v) for a, v in flat.items()})
        assert (r_p, t_p, tr_p) == (r_f, t_f, tr_f)
        for a in obs_p:
            np.testing.assert_array_equal(obs_p[a], obs_f[a]["observation"])


def test_parallel_flat_actions_bad_input_and_flags():
    env = AerialHighwayParallelEnv(SHORT, flat_actions=True)
    env.reset(seed=0)
    good = {a: 5 for a in env.agents}
    with pytest.raises(ValueError, match=r"action of uav_1 = 25 is invalid: allowed 0..24"):
        env.step({**good, "uav_1": 25})
    with pytest.raises(ValueError, match=r"uav_0 = -1 is invalid"):
        env.step({**good, "uav_0": -1})
    with pytest.raises(ValueError, match=r"shape \(2,\): expected one integer"):
        env.step({**good, "uav_2": np.array([1, 0])})
    with pytest.raises(ValueError, match="dtype float"):
        env.step({**good, "uav_0": 1.0})
    assert env.core.slot[0] == 0
    for flag in ("flat_actions", "ignore_done_actions", "dict_obs", "radio_info"):
        with pytest.raises(ValueError, match=f"{flag} = 'yes' is invalid: allowed True or False"):
            AerialHighwayParallelEnv(SHORT, **{flag: "yes"})
    env.configure({"association.n_rf": 3})  # configure keeps the view's options
    assert env.action_space("uav_0") == gymnasium.spaces.Discrete(15)
    assert env.flat_actions and not env.ignore_done_actions


def test_parallel_step_after_the_end_needs_reset():
    env = AerialHighwayParallelEnv(with_overrides(SHORT, {"episode.duration": 1}))
    env.reset(seed=0)
    env.step({a: np.array([1, 0]) for a in env.agents})
    assert env.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})


# ----------------------------------------------------------------------------------------------- gymnasium
def test_registered_on_import_and_passes_check_env():
    assert skylane.ENV_ID in gymnasium.registry
    env = gymnasium.make(skylane.ENV_ID, config=SHORT)
    assert isinstance(env.unwrapped, AerialHighwayEnv)
    check_env(env.unwrapped, skip_render_check=True)  # render is covered in test_render.py
    U, D = 5, env.unwrapped.core.obs_dim
    assert env.observation_space.shape == (U * D,)
    assert env.action_space.nvec.tolist() == [5, 5] * U


def test_gym_reward_is_the_mean_over_flying_uavs_and_termination_semantics():
    env = AerialHighwayEnv(_collision_config())
    rng = np.random.default_rng(3)
    saw_partial = False
    for seed in range(6):
        env.reset(seed=seed)
        done = False
        while not done:
            flying_before = env.core.flying[0].copy()
            obs, reward, terminated, truncated, info = env.step(rng.integers(0, 5, size=10))
            flying = info["acted"]
            np.testing.assert_array_equal(flying, flying_before)
            per_uav = info["r_tran"] + info["r_comm"]
            # the mean over the UAVs that flew in this step, not over all five
            assert reward == pytest.approx(per_uav[flying].mean())
            assert not per_uav[~flying].any()
            saw_partial |= bool((~flying).any())
            done = terminated or truncated
            assert not (terminated and truncated)
            if terminated:
                assert info["terminated"].any() and not info["truncated"].any()
            # a done UAV observes zeros
            for k in np.flatnonzero(info["terminated"]):
                assert not obs.reshape(5, -1)[k].any()
        assert "metrics" in info and "episode" not in info
    assert saw_partial, "no step with a UAV already down: the mean-over-flying path was not exercised"


def test_gym_bad_actions():
    env = AerialHighwayEnv(SHORT)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(9,\)"):
        env.step(np.zeros(9, dtype=np.int64))
    bad = np.zeros(10, dtype=np.int64)
    bad[6] = 7  # UAV 3's meta-action
    with pytest.raises(ValueError, match="transport action 7 of UAV 3"):
        env.step(bad)
    obs, *_ = env.step(np.ones((5, 2), dtype=np.int64))  # the [U, 2] form is accepted too
    assert obs.shape == (5 * env.core.obs_dim,)


def test_check_actions_ignores_dead_uavs_and_names_the_culprit():
    a = np.array([[[1, 0], [9, 9]], [[1, 2], [3, 6]]])
    flying = np.array([[True, False], [True, True]])
    # env copy 0's UAV 1 is dead: its (9, 9) is ignored; env copy 1's UAV 1 has candidate 6 >= n_rf = 5
    with pytest.raises(ValueError, match=r"communication action 6 of UAV 1 \(env copy 1\)"):
        check_actions(a, flying, DIMS)
    flying[1, 1] = False
    assert check_actions(a, flying, DIMS).dtype == np.int64


def test_make_vec_steps_with_same_step_autoreset():
    env = gymnasium.make_vec(
        skylane.ENV_ID, num_envs=3, vectorization_mode="vector_entry_point", config=SHORT
    )
    assert isinstance(env, AerialHighwayVectorEnv) and env.num_envs == 3
    assert env.metadata["autoreset_mode"] == gymnasium.vector.AutoresetMode.SAME_STEP
    obs, info = env.reset(seed=7)
    D = env.single_observation_space.shape[0]
    assert obs.shape == (3, D) and obs.dtype == np.float32
    core = AerialHighwayCore(SHORT, n_envs=3)
    np.testing.assert_array_equal(obs, core.reset(seed=7)[0].reshape(3, -1))
    rng = np.random.default_rng(0)
    for _ in range(SHORT.episode.duration):
        act = random_actions(rng, 3, 5)
        obs, rewards, terms, truncs, info = env.step(act.reshape(3, -1))
        res = core.step(act)
        assert obs in env.observation_space
        np.testing.assert_array_equal(obs, res.obs.reshape(3, -1))
        assert (
            rewards.shape == (3,)
            and info["r_tran"].shape == (3, 5)
            and info["action_mask"].shape == (3, 5, 10)
        )
        np.testing.assert_array_equal(info["action_mask"], res.mask.astype(np.int8))
    # every copy reaches the time limit at slot 8 (or ended earlier when all collided)
    assert "final_obs" in info
    ended = terms | truncs
    np.testing.assert_array_equal(info["_final_obs"], ended)
    for e in np.flatnonzero(ended):
        np.testing.assert_array_equal(info["final_obs"][e], res.next_obs[e].reshape(-1))
        assert info["final_info"]["length"][e] <= SHORT.episode.duration
        assert not np.array_equal(
            info["final_obs"][e], obs[e]
        )  # the returned obs already starts the next episode
    env.close()


def test_vector_reset_takes_one_seed_per_copy():
    env = AerialHighwayVectorEnv(2, config=SHORT)
    both, _ = env.reset(seed=[1, 2])
    again, _ = env.reset(seed=[1, 2])
    swapped, _ = env.reset(seed=[2, 1])
    np.testing.assert_array_equal(both, again)
    np.testing.assert_array_equal(swapped[0], both[1])  # copy i's episode is its seed's alone
    with pytest.raises(ValueError, match="one int, or 2 non-negative ints"):
        env.reset(seed=[1, 2, 3])


def test_gymnasium_episode_statistics_wrappers_see_the_episode():
    from gymnasium.wrappers import RecordEpisodeStatistics
    from gymnasium.wrappers.vector import RecordEpisodeStatistics as VectorStatistics

    env = RecordEpisodeStatistics(gymnasium.make(skylane.ENV_ID, config=SHORT))
    env.reset(seed=0)
    for _ in range(SHORT.episode.duration):
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
        if terminated or truncated:
            break
    assert info["episode"]["l"] == info["metrics"]["length"]  # the wrapper's and skylane's, side by side
    for mode in ("sync", "vector_entry_point"):
        venv = VectorStatistics(
            gymnasium.make_vec(skylane.ENV_ID, num_envs=2, vectorization_mode=mode, config=SHORT)
        )
        venv.reset(seed=0)
        for _ in range(SHORT.episode.duration):
            *_, info = venv.step(venv.action_space.sample())
        assert "episode" in info, mode
        venv.close()


def test_highway_env_style_configs():
    env = gymnasium.make(skylane.ENV_ID, config={"bs": {"n_bs": 7}, "episode.duration": 6})
    assert env.unwrapped.core.n_bs == 7 and env.unwrapped.config.episode.duration == 6
    defaults = env.unwrapped.default_config()
    assert defaults["bs"]["n_bs"] == 15 and defaults["association"]["n_rf"] == 5
    env.unwrapped.configure({"association": {"n_rf": 3}})
    assert env.unwrapped.core.n_bs == 7 and env.action_space.nvec.tolist() == [5, 3] * 5
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    with pytest.raises(ConfigError, match=r"bs\.nbs"):
        gymnasium.make(skylane.ENV_ID, config={"bs": {"nbs": 7}})
    vec = gymnasium.make_vec(
        skylane.ENV_ID, num_envs=3, vectorization_mode="vector_entry_point", config={"bs.n_bs": 4}
    )
    assert vec.unwrapped.core.n_bs == 4 and vec.num_envs == 3
    vec.unwrapped.configure({"bs.n_bs": 5})
    assert vec.unwrapped.core.n_bs == 5 and vec.num_envs == 3
    par = skylane.parallel_env(config={"uavs": {"n_uavs": 3}})
    assert par.possible_agents == ["uav_0", "uav_1", "uav_2"]
    par.configure({"uavs.n_uavs": 2})
    par.reset(seed=0)
    assert par.agents == ["uav_0", "uav_1"]


def test_sb3_ppo_and_maskable_ppo_train_a_few_thousand_steps():
    sb3 = pytest.importorskip("stable_baselines3")
    contrib = pytest.importorskip("sb3_contrib")
    from stable_baselines3.common.monitor import Monitor

    env = Monitor(gymnasium.make(skylane.ENV_ID, config=SHORT))
    model = sb3.PPO("MlpPolicy", env, n_steps=512, batch_size=64, n_epochs=2, seed=0, device="cpu")
    model.learn(2048)
    action, _ = model.predict(env.reset(seed=0)[0], deterministic=True)
    assert action.shape == (10,) and len(env.get_episode_rewards()) == 2048 // SHORT.episode.duration
    # Monitor writes info["episode"]; skylane's own metrics stay beside it
    env.reset(seed=1)
    for _ in range(SHORT.episode.duration):
        *_, info = env.step(env.action_space.sample())
    assert {"r", "l", "t"} <= set(info["episode"]) and info["metrics"]["length"] == SHORT.episode.duration

    masked = contrib.MaskablePPO(
        "MlpPolicy", gymnasium.make(skylane.ENV_ID, config=SHORT), n_steps=512, batch_size=64, n_epochs=1, seed=0,
        device="cpu",
    )  # fmt: skip
    masked.learn(1024)
    single = gymnasium.make(skylane.ENV_ID, config=SHORT).unwrapped
    obs, _ = single.reset(seed=2)
    for _ in range(SHORT.episode.duration):
        mask = single.action_masks()
        action, _ = masked.predict(obs, action_masks=mask, deterministic=True)
        comm = mask.reshape(5, -1)[:, 5:]
        assert all(comm[k, action[2 * k + 1]] for k in range(5) if comm[k].any())  # never a masked BS
        obs, _, terminated, truncated, _ = single.step(action)
        if terminated or truncated:
            break


def test_parallel_state_max_cycles_and_dict_observations():
    env = skylane.parallel_env(config=SHORT, max_cycles=5, dict_obs=True)
    obs, infos = env.reset(seed=3)
    assert env.state().shape == env.state_space.shape
    np.testing.assert_array_equal(
        env.state(), np.concatenate([obs[a]["observation"] for a in env.possible_agents])
    )
    for agent in env.agents:
        assert env.observation_space(agent).contains(obs[agent])
        for branch, info_branch in zip(obs[agent]["action_mask"], infos[agent]["action_mask"], strict=True):
            np.testing.assert_array_equal(branch, info_branch)
        env.action_space(agent).sample(
            mask=obs[agent]["action_mask"]
        )  # MultiDiscrete's masked sampling takes it
    steps = 0
    while env.agents:
        obs, _, _, _, infos = env.step({a: np.array([1, 0]) for a in env.agents})
        steps += 1
        for agent in obs:
            assert env.observation_space(agent).contains(obs[agent])
            np.testing.assert_array_equal(
                np.concatenate(obs[agent]["action_mask"]), np.concatenate(infos[agent]["action_mask"])
            )
    assert steps == 5  # max_cycles is the episode length


def test_parallel_api_test_passes_with_dict_observations():
    """PettingZoo's API test samples each agent's action with the observation's own mask (issue 29)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_api_test(skylane.parallel_env(config=SHORT, dict_obs=True), num_cycles=20)


def test_gym_dict_observations():
    env = gymnasium.make(skylane.ENV_ID, config=SHORT, dict_obs=True)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    np.testing.assert_array_equal(obs["action_mask"], info["action_mask"].reshape(-1))
    np.testing.assert_array_equal(obs["action_mask"].astype(bool), env.unwrapped.action_masks())
    obs, *_ = env.step(env.action_space.sample())
    assert env.observation_space.contains(obs)
