"""Robot state of a rig without ROS, from a table (`--proprio FILE.parquet|csv`; columns in schemas/README.md):

  t_us                         int, us on the recording's clock (the events' clock of .raw / .aedat4 files, the
                               host clock of ROS recordings); need not be sorted
  joint_<name> ...             arm joint positions, rad (any number, in the table's column order)
  gripper                      opening in [0, 1], 1 = fully open
  eef_x, eef_y, eef_z          end-effector position, m, robot base frame
  eef_qx, eef_qy, eef_qz, eef_qw   end-effector orientation quaternion
Every column but t_us is optional; a missing group is NaN (joints: none). Each frame takes the last sample at or
before it (frames before the first sample take the first), as for ROS topics; joint velocities are the time
derivative of the positions.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from echo_data.io.proprio import previous_sample
from echo_data.store.errors import DatasetError

POS_COLUMNS = ("eef_x", "eef_y", "eef_z")
QUAT_COLUMNS = ("eef_qx", "eef_qy", "eef_qz", "eef_qw")


@dataclass(frozen=True)
class ProprioTable:
    """Samples sorted by time: t_ns (S,) int64; joints (S, J) float64 rad with their names; gripper (S,); pos
    (S, 3); quat (S, 4) (NaN where the table has no such columns)."""

    t_ns: np.ndarray
    joint_names: list[str]
    joints: np.ndarray
    gripper: np.ndarray
    pos: np.ndarray
    quat: np.ndarray

    def at_frames(self, frame_ns: np.ndarray) -> dict[str, np.ndarray]:
        """joints (F, J), joint_velocity (F, J) rad/s, gripper (F,), pos (F, 3), quat (F, 4) at each frame."""
        idx = previous_sample(self.t_ns, frame_ns)
        if len(self.t_ns) > 1 and self.joints.shape[1]:
            velocity = np.gradient(self.joints, self.t_ns * 1e-9, axis=0)
        else:
            velocity = np.zeros_like(self.joints)
        return {"joints": self.joints[idx], "joint_velocity": velocity[idx], "gripper": self.gripper[idx],
                "pos": self.pos[idx], "quat": self.quat[idx]}


def read_proprio(path: Path) -> ProprioTable:
    """Read and check the table. Raises DatasetError naming the file and the column at fault."""
    import pyarrow as pa

    path = Path(path)
    if not path.is_file():
        raise DatasetError(path, "no such proprioception file", "give a .parquet or .csv file (see schemas/README.md)")
    try:
        if path.suffix.lower() == ".parquet":
            import pyarrow.parquet as pq

            table = pq.read_table(path)
        elif path.suffix.lower() == ".csv":
            import pyarrow.csv as pcsv

            table = pcsv.read_csv(path)
        else:
            raise DatasetError(path, f"unknown table type '{path.suffix}'", "give a .parquet or .csv file")
    except pa.ArrowException as exc:
        raise DatasetError(path, f"unreadable table ({exc})", "check the file") from None
    names = table.column_names
    if "t_us" not in names:
        raise DatasetError(path, f"no t_us column (columns: {', '.join(names)})", "add the sample times in us as t_us")
    if table.num_rows == 0:
        raise DatasetError(path, "the table has no rows", "record the robot state during the recording")

    def column(name: str, dtype=np.float64) -> np.ndarray:
        try:
            values = table.column(name).to_numpy(zero_copy_only=False).astype(dtype)
        except (pa.ArrowException, ValueError, TypeError) as exc:
            raise DatasetError(path, f"column {name} is not numeric ({exc})", "give numbers") from None
        return values

    t = column("t_us", np.int64)
    order = np.argsort(t, kind="stable")
    joint_names = [n for n in names if n.startswith("joint_")]
    joints = np.stack([column(n) for n in joint_names], axis=1) if joint_names else np.zeros((len(t), 0))
    gripper = column("gripper") if "gripper" in names else np.full(len(t), np.nan)
    groups = []
    for cols in (POS_COLUMNS, QUAT_COLUMNS):
        present = [c for c in cols if c in names]
        if present and len(present) != len(cols):
            raise DatasetError(path, f"columns {', '.join(present)} without {', '.join(c for c in cols if c not in present)}",
                               f"give all of {', '.join(cols)} or none")
        groups.append(np.stack([column(c) for c in cols], axis=1) if present else np.full((len(t), len(cols)), np.nan))
    return ProprioTable(t[order] * 1000, [n[len("joint_"):] for n in joint_names], joints[order], gripper[order],
                        groups[0][order], groups[1][order])
