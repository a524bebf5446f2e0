"""Policy samples over format v1: keystep and chunk samples against the tables, windows, context, conventions."""
import pickle
from dataclasses import replace

import numpy as np
import pytest
import torch

from echo_data.events import episode_volume, keystep_window
from echo_data.store import Dataset, DatasetError
from echo_data.store.synthetic import synthetic_dataset
from echo_model.policy.context import context_slots
from echo_data.loader import split_episodes
from echo_model.recipes import policy_config
from echo_model.policy.conventions import (action_target, matrix_to_rot6d, pose_action, quat_to_matrix, rot6d_to_matrix, tokenize)
from echo_model.policy.samples import (EpisodeTables, PolicySamples, normalization_stats, next_keystep,
                                       sample_state_actions, target_keystep)

pytestmark = pytest.mark.usefixtures("one_torch_thread")

SIZE = 64
FRAMES = 24


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    return synthetic_dataset(tmp_path_factory.mktemp("pol") / "ds", num_episodes=3, seed=2, episodes_per_shard=2,
                             num_frames=FRAMES, height=SIZE, width=SIZE, num_keysteps=5)


def all_episodes(root):
    train, _ = split_episodes([root], 0.0)
    return train


def test_keystep_samples_follow_the_tables(root):
    config = policy_config("tiny", "full")
    samples = PolicySamples(all_episodes(root), config, shuffle=False)
    assert len(samples) == 3 * 4  # keysteps 0..3 of 5 have a next keystep
    ds = Dataset(root)
    for position in range(len(samples)):
        item = samples[position]
        e, k = int(item["episode"]), int(item["index"])
        assert (e, k) == (position // 4, position % 4)
        ep = ds.episode(e)
        keys, steps = ep.keysteps.to_pydict(), ep.steps.to_pydict()
        f = keys["frame"][k]
        assert item["rgb"].dtype.is_floating_point is False and np.array_equal(item["rgb"].numpy(), ep.frame(f))
        eef = np.array(steps["eef_pos"][f])
        state = item["state"].numpy()
        np.testing.assert_allclose(state[:3], eef, atol=1e-6)
        np.testing.assert_allclose(state[3:9], matrix_to_rot6d(quat_to_matrix(np.array(steps["eef_quat"][f]))), atol=1e-6)
        assert state[9] == pytest.approx(steps["gripper"][f])
        action = item["actions"].numpy()
        assert action.shape == (1, 10)
        np.testing.assert_allclose(action[0, :3], np.array(keys["target_pos"][k + 1]) - eef, atol=1e-6)
        np.testing.assert_allclose(rot6d_to_matrix(action[0, 3:9]), quat_to_matrix(np.array(keys["target_quat"][k + 1])),
                                   atol=1e-6)
        assert action[0, 9] == keys["gripper_command"][k + 1]
        np.testing.assert_array_equal(item["events"].numpy(), episode_volume(ep, *keystep_window(ep.keysteps, k)))
        np.testing.assert_array_equal(item["future_events"].numpy(),
                                      episode_volume(ep, keys["t_us"][k], keys["t_us"][k + 1]))
        assert bool(item["future_valid"]) and item["future_events"].abs().sum() > 0
        if k == 0:
            assert not item["events"].any()  # keystep 0 has an empty segment
        centres, mask = context_slots(np.array(steps["eef_pos"][: f + 1]), config.context)
        np.testing.assert_array_equal(item["context_centres"].numpy(), centres)
        np.testing.assert_array_equal(item["context_mask"].numpy(), mask)
        assert bytes((item["language"][item["language"] > 0] - 1).tolist()).decode() == ep.info["instruction"]


def test_dense_keystep_samples_aim_at_the_next_unreached_keystep(root):
    config = replace(policy_config("tiny", "full"), dense_keysteps=True)
    sparse = PolicySamples(all_episodes(root), policy_config("tiny", "full"), shuffle=False)
    samples = PolicySamples(all_episodes(root), config, shuffle=False)
    ep = Dataset(root).episode(0)
    keys, t = ep.keysteps.to_pydict(), ep.t_us
    frames = keys["frame"]
    tables = samples.tables[(0, 0)]
    assert len(samples) == 3 * frames[-1]  # every frame before the last keystep
    for f in range(frames[-1]):
        item = samples[f]
        assert int(item["index"]) == f and np.array_equal(item["rgb"].numpy(), ep.frame(f))
        k = target_keystep(config, tables, f)
        assert k >= next(i for i, kf in enumerate(frames) if kf > f)  # the next keystep after f, or one past it
        last = max([kf for kf in frames if kf < f], default=f)  # the last keystep before f
        np.testing.assert_allclose(item["actions"].numpy()[0, :3],
                                   np.array(keys["target_pos"][k]) - tables.eef_pos[f], atol=1e-6)
        np.testing.assert_array_equal(item["events"].numpy(), episode_volume(ep, t[last], t[f]))
        np.testing.assert_array_equal(item["future_events"].numpy(), episode_volume(ep, t[f], t[frames[k]]))
        if f in frames and k == next_keystep(tables, f):  # at a keystep frame the dense sample is the keystep sample
            sparse_item = sparse[frames.index(f)]
            for key in ("actions", "events", "future_events", "state", "context_centres"):
                assert torch.equal(item[key], sparse_item[key]), key
    with pytest.raises(ValueError, match="keystep mode only"):
        replace(policy_config("tiny", "full", "chunk"), dense_keysteps=True)


def test_last_segment_windows_hold_the_last_whole_keystep_segment(root):
    config = replace(policy_config("tiny", "full"), dense_keysteps=True, dense_last_segment=True)
    since = PolicySamples(all_episodes(root), replace(config, dense_last_segment=False), shuffle=False)
    samples = PolicySamples(all_episodes(root), config, shuffle=False)
    ep = Dataset(root).episode(0)
    frames, t = ep.keysteps.to_pydict()["frame"], ep.t_us
    assert frames[0] == 0 and len(frames) >= 3
    for f in range(frames[-1]):
        item, other = samples[f], since[f]
        last = max(i for i, kf in enumerate(frames) if kf <= f)  # the last keystep at or before f
        window = (t[frames[last - 1]], t[frames[last]]) if last else (t[f], t[f])
        np.testing.assert_array_equal(item["events"].numpy(), episode_volume(ep, *window))
        if last == 0:
            assert not item["events"].any()  # before keystep 1 the closed loop has seen no move yet
        for key in ("actions", "future_events", "state", "rgb"):  # only the observed window differs
            assert torch.equal(item[key], other[key]), key
        if f in frames:  # at a keystep frame both windows are its segment
            assert torch.equal(item["events"], other["events"])
    between = [f for f in range(frames[-1]) if f not in frames and f > frames[1]]
    assert between and any(not torch.equal(samples[f]["events"], since[f]["events"]) for f in between)
    with pytest.raises(ValueError, match="add --dense-keysteps"):
        replace(policy_config("tiny", "full"), dense_last_segment=True)


def approach_then_grasp(turn_at_frame_9_rad: float = 0.0) -> EpisodeTables:
    """Keysteps at frames 0, 10, 14, 20: reach (0.1, 0, 0) open, close the fingers there, lift 10 cm closed. The
    eef is 15 mm short at frame 8, 5 mm at frame 9; the fingers close over frames 11-13 (1.0 -> 0.31, 0.30 at the
    keystep frame 14)."""
    x = np.array([0.0] * 8 + [0.085, 0.095] + [0.1] * 11)
    z = np.array([0.0] * 15 + [0.02, 0.04, 0.06, 0.08, 0.09, 0.1])
    eef_pos = np.stack([x, np.zeros(21), z], 1)
    eef_quat = np.tile([0.0, 0.0, 0.0, 1.0], (21, 1))
    eef_quat[9] = [0.0, 0.0, np.sin(turn_at_frame_9_rad / 2), np.cos(turn_at_frame_9_rad / 2)]
    gripper = np.array([1.0] * 11 + [0.7, 0.4, 0.31] + [0.3] * 7)
    return EpisodeTables(
        t_us=np.arange(21, dtype=np.int64) * 50_000, eef_pos=eef_pos, eef_quat=eef_quat, gripper=gripper,
        gripper_command=np.where(np.arange(21) >= 10, 1.0, -1.0), keystep_frame=np.array([0, 10, 14, 20]),
        target_pos=np.array([[0.0, 0, 0], [0.1, 0, 0], [0.1, 0, 0], [0.1, 0, 0.1]]),
        target_quat=np.tile([0.0, 0.0, 0.0, 1.0], (4, 1)), keystep_gripper=np.array([-1.0, -1.0, 1.0, 1.0]),
        instruction="grasp")


def test_dense_samples_skip_the_keysteps_the_arm_has_reached():
    dense = replace(policy_config("tiny", "rgb"), dense_keysteps=True)
    tables = approach_then_grasp()
    # 15 mm short: still the approach; 5 mm short with open fingers: the arrival, so close them (keystep 2);
    # fingers still closing: close; fingers settled (0.31 vs 0.30): lift; the last keystep is the last target.
    expected = {0: 1, 7: 1, 8: 1, 9: 2, 10: 2, 11: 2, 12: 2, 13: 3, 14: 3, 19: 3}
    assert {f: target_keystep(dense, tables, f) for f in expected} == expected
    assert [next_keystep(tables, f) for f in (8, 9, 13)] == [1, 1, 2]  # the next keystep, for comparison
    _, actions = sample_state_actions(dense, tables, 9)
    np.testing.assert_allclose(actions[0, :3], [0.005, 0.0, 0.0], atol=1e-9)
    assert actions[0, -1] == 1.0  # close the fingers
    # Turned 0.2 rad off the target (the follower's tolerance is 0.1 rad): not yet arrived.
    assert target_keystep(dense, approach_then_grasp(0.2), 9) == 1
    # The paper's keystep samples (keystep frames only) keep the next keystep.
    assert target_keystep(policy_config("tiny", "rgb"), tables, 9) == 1


def test_chunk_samples_clamp_at_the_end_and_mask_missing_future(root):
    config = policy_config("tiny", "full", "chunk")
    samples = PolicySamples(all_episodes(root), config, shuffle=False)
    assert len(samples) == 3 * (FRAMES - 1)
    ep = Dataset(root).episode(0)
    steps = ep.steps.to_pydict()
    eef = np.array(steps["eef_pos"])
    for f in (0, 5, FRAMES - config.horizon - 1, FRAMES - config.horizon, FRAMES - 2):
        item = samples[f]
        assert int(item["index"]) == f and int(item["episode"]) == 0
        actions = item["actions"].numpy()
        assert actions.shape == (16, 10)
        for h in range(16):
            j = min(f + 1 + h, FRAMES - 1)
            np.testing.assert_allclose(actions[h, :3], eef[j] - eef[f], atol=1e-6)
            assert actions[h, 9] == steps["action"][min(f + h, FRAMES - 1)][-1]
        t = ep.t_us
        np.testing.assert_array_equal(item["events"].numpy(), episode_volume(ep, t[max(f - 16, 0)], t[f]))
        assert bool(item["future_valid"]) == (f + 16 < FRAMES)
        if bool(item["future_valid"]):
            np.testing.assert_array_equal(item["future_events"].numpy(), episode_volume(ep, t[f], t[f + 16]))
        else:
            assert not item["future_events"].any()


def test_variants_produce_only_their_keys(root):
    sel = all_episodes(root)
    rgb = PolicySamples(sel, policy_config("tiny", "rgb"))[0]
    assert set(rgb) == {"rgb", "state", "language", "actions", "dataset", "episode", "index"}
    no_context = PolicySamples(sel, policy_config("tiny", "no-context"))[0]
    assert "context_centres" not in no_context and "future_events" in no_context
    no_foresight = PolicySamples(sel, policy_config("tiny", "no-foresight"))[0]
    assert "future_events" not in no_foresight and "context_mask" in no_foresight


def test_stream_is_seeded_and_visits_every_sample_each_epoch(root):
    config = policy_config("tiny", "rgb")
    a = PolicySamples(all_episodes(root), config, seed=7)
    b = pickle.loads(pickle.dumps(a))  # what a DataLoader worker receives
    n = len(a)
    ids = [a.sample_id(p) for p in range(2 * n)]
    assert ids == [b.sample_id(p) for p in range(2 * n)]
    assert sorted(ids[:n]) == sorted(ids[n:]) == sorted(map(tuple, a.index.tolist()))
    assert ids[:n] != ids[n:]  # each epoch has its own order
    assert ids != [PolicySamples(all_episodes(root), config, seed=8).sample_id(p) for p in range(2 * n)]
    np.testing.assert_array_equal(a[3]["rgb"].numpy(), b[3]["rgb"].numpy())


def test_normalization_stats(root):
    samples = PolicySamples(all_episodes(root), policy_config("tiny", "rgb"), shuffle=False)
    stats = normalization_stats(samples)
    states = np.stack([samples[p]["state"].numpy() for p in range(len(samples))])
    actions = np.stack([samples[p]["actions"].numpy()[0] for p in range(len(samples))])
    np.testing.assert_allclose(stats["state_mean"], states.mean(0), atol=1e-6)
    np.testing.assert_allclose(stats["action_std"], actions.std(0), atol=1e-6)


def test_size_mismatch_is_a_dataset_error(tmp_path, root):
    other = synthetic_dataset(tmp_path / "small", num_episodes=1, num_frames=10, height=32, width=32)
    train, _ = split_episodes([root, other], 0.0)
    with pytest.raises(DatasetError, match="sizes differ"):
        PolicySamples(train, policy_config("tiny", "rgb"))


def test_rotation_and_action_conventions():
    rng = np.random.default_rng(0)
    quats = rng.normal(size=(50, 4))
    m = quat_to_matrix(quats)
    np.testing.assert_allclose(m @ np.swapaxes(m, -1, -2), np.broadcast_to(np.eye(3), m.shape), atol=1e-12)
    np.testing.assert_allclose(rot6d_to_matrix(matrix_to_rot6d(m)), m, atol=1e-12)
    np.testing.assert_allclose(quat_to_matrix(-quats), m, atol=1e-12)  # q and -q are one rotation, one 6D vector
    # Gram-Schmidt maps a perturbed 6D vector back onto a rotation
    noisy = rot6d_to_matrix(matrix_to_rot6d(m) + rng.normal(0, 0.05, (50, 6)))
    np.testing.assert_allclose(np.linalg.det(noisy), 1.0, atol=1e-9)
    eef = np.array([0.5, 0.1, 1.0])
    action = pose_action(eef, np.array([0.55, 0.0, 0.95]), np.array([1.0, 0.0, 0.0, 0.0]), 1.0)
    target = action_target(action, eef)
    np.testing.assert_allclose(target.pos, [0.55, 0.0, 0.95], atol=1e-6)
    np.testing.assert_allclose(target.rot, np.diag([1.0, -1.0, -1.0]), atol=1e-6)  # top-down: 180 deg about x
    assert target.gripper == 1.0 and action_target(replace_gripper(action, -0.2), eef).gripper == -1.0


def replace_gripper(action, value):
    out = action.copy()
    out[9] = value
    return out


def test_tokenize_bytes():
    ids = tokenize("open é", 10)
    assert ids.dtype == np.int64 and ids.shape == (10,)
    assert ids[:7].tolist() == [c + 1 for c in "open é".encode()] and not ids[7:].any()
    assert tokenize("x" * 20, 8).tolist() == [ord("x") + 1] * 8


def test_config_round_trips_through_a_dict():
    from echo_model.config_dicts import from_dict, to_dict
    from echo_model.policy.config import PolicyConfig

    config = replace(policy_config("tiny", "foresight-in-expert", "chunk"), flow_steps=7)
    assert from_dict(PolicyConfig, to_dict(config)) == config
