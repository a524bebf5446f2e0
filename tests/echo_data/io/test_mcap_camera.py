"""export-mcap's /tf (base -> eef -> wrist_camera) and CameraInfo: values from the episode and the sim camera."""
import dataclasses

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from echo_data.export.camera import SIM_WRIST_CAMERA
from echo_data.io.exporter import CAMERA_INFO_TOPIC, TF_TOPIC, export_episode
from echo_data.store.synthetic import synthetic_config, synthetic_dataset, synthetic_episode
from echo_data.store.writer import DatasetWriter


def sim_like_dataset(root):
    """A synthetic episode labelled as made by the simulator's Panda wrist camera."""
    config = {**synthetic_config(1, 8, 32, 32, 3), "source": "sim",
              "sim": {"robot": "Panda", "camera": "robot0_eye_in_hand"}}
    writer = DatasetWriter(root, config, rgb_size=(32, 32), event_size=(32, 32))
    episode = synthetic_episode(0, 1, num_frames=8, height=32, width=32, num_keysteps=3)
    writer.write_shard([dataclasses.replace(episode, source="sim")])
    writer.finish()
    return root


def messages(path, topic):
    with open(path, "rb") as f:
        return [(m.log_time, msg) for _, _, m, msg in
                make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(topics=[topic])]


def test_tf_chain_and_camera_info_of_a_simulated_episode(tmp_path):
    from echo_data.store import Dataset

    root = sim_like_dataset(tmp_path / "ds")
    out = tmp_path / "ep.mcap"
    counts = export_episode(root, 0, out, progress=False)
    ep = Dataset(root).episode(0)
    tf = messages(out, TF_TOPIC)
    assert counts[TF_TOPIC] == len(tf) == ep.num_frames
    pos = np.asarray(ep.steps.column("eef_pos").to_pylist())
    quat = np.asarray(ep.steps.column("eef_quat").to_pylist())
    for f, (log_time, msg) in enumerate(tf):
        base, mount = msg.transforms
        assert (base.header.frame_id, base.child_frame_id) == ("base", "eef")
        t, r = base.transform.translation, base.transform.rotation
        np.testing.assert_allclose([t.x, t.y, t.z], pos[f], rtol=1e-6)
        np.testing.assert_allclose([r.x, r.y, r.z, r.w], quat[f], rtol=1e-6)
        assert (mount.header.frame_id, mount.child_frame_id) == ("eef", "wrist_camera")
        t, r = mount.transform.translation, mount.transform.rotation
        assert [t.x, t.y, t.z] == list(SIM_WRIST_CAMERA.pos) and [r.x, r.y, r.z, r.w] == list(SIM_WRIST_CAMERA.quat_xyzw)
    infos = messages(out, CAMERA_INFO_TOPIC)
    assert len(infos) == ep.num_frames
    info = infos[3][1]
    focal = 16 / np.tan(np.radians(75.0) / 2)  # 32 rows under a 75 deg vertical field of view
    assert info.header.frame_id == "wrist_camera" and (info.height, info.width) == (32, 32)
    np.testing.assert_allclose(info.k, [focal, 0, 15.5, 0, focal, 15.5, 0, 0, 1])
    assert infos[3][0] == tf[3][0]  # stamped with its frame


def test_recordings_get_base_to_eef_only(tmp_path):
    root = synthetic_dataset(tmp_path / "ds", num_episodes=1, num_frames=6, height=16, width=16, num_keysteps=2)
    counts = export_episode(root, 0, tmp_path / "ep.mcap", progress=False)
    tf = messages(tmp_path / "ep.mcap", TF_TOPIC)
    assert counts[CAMERA_INFO_TOPIC] == 0 and len(tf) == 6
    assert [(t.header.frame_id, t.child_frame_id) for t in tf[0][1].transforms] == [("base", "eef")]


@pytest.mark.filterwarnings("ignore")
def test_the_sim_camera_mount_matches_the_robosuite_model():
    """The constant equals the optical frame of `robot0_eye_in_hand` in the grip site's frame, read from MuJoCo."""
    from echo_data.sim.env import WRIST_CAMERA, WristEnv
    from echo_data.sim.geometry import mat_to_quat
    from echo_data.sim.tasks import make_task

    env = WristEnv(make_task("laptop"), resolution=32)
    env.reset_episode(seed=0)
    model, data = env.sim.model, env.sim.data
    cam = model.camera_name2id(WRIST_CAMERA)
    site_pos, site_rot = env.eef_world
    cam_rot = np.asarray(data.cam_xmat[cam]).reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])  # MuJoCo -> optical
    np.testing.assert_allclose(site_rot.T @ (np.asarray(data.cam_xpos[cam]) - site_pos), SIM_WRIST_CAMERA.pos, atol=1e-6)
    q = mat_to_quat(site_rot.T @ cam_rot)
    assert abs(abs(np.dot(q, SIM_WRIST_CAMERA.quat_xyzw)) - 1) < 1e-6
    assert model.cam_fovy[cam] == SIM_WRIST_CAMERA.fovy_deg
