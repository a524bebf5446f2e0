"""The PCA basis that compresses concatenated teacher layers to `pca_dim` dims: fit, apply, save, load.

The fit accumulates the token covariance in float64 (on the teacher's device, shifted by the first batch's mean
for accuracy), takes the top eigenvectors with numpy and casts them to float32. Each component's sign is fixed
so its largest-magnitude entry is positive: the same sample gives the same bytes.
The file is an .npz written with fixed zip timestamps, so refitting the same sample reproduces its hash.
"""
from __future__ import annotations

import hashlib
import io
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from echo_data.store.errors import DatasetError
from echo_data.store.tempnames import replacing
from echo_data.teacher.errors import TeacherError

_ZIP_DATE = (1980, 1, 1, 0, 0, 0)


@dataclass(frozen=True)
class PcaBasis:
    """mean: (F,) float32; components: (k, F) float32 with orthonormal rows, by decreasing variance;
    explained_variance: (k,) float32 variance along each component (NaN when loaded from a file without it)."""

    mean: np.ndarray
    components: np.ndarray
    explained_variance: np.ndarray

    @property
    def in_features(self) -> int:
        return int(self.mean.shape[0])

    @property
    def out_features(self) -> int:
        return int(self.components.shape[0])

    def project(self, tokens: torch.Tensor) -> torch.Tensor:
        """(..., F) float32 -> (..., k): (tokens - mean) @ components.T, on the tokens' device."""
        mean = torch.from_numpy(self.mean).to(tokens.device)
        comps = torch.from_numpy(self.components).to(tokens.device)
        return (tokens - mean) @ comps.T

    def save(self, path: Path) -> None:
        """Write `path` atomically (temp file + rename); same basis, same bytes."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_STORED) as zf:
            for key in ("mean", "components", "explained_variance"):
                info = zipfile.ZipInfo(f"{key}.npy", date_time=_ZIP_DATE)
                with zf.open(info, "w") as fh:
                    np.lib.format.write_array(fh, np.ascontiguousarray(getattr(self, key), np.float32),
                                              allow_pickle=False)
        with replacing(path) as tmp:
            tmp.write_bytes(buf.getvalue())


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def load_basis(path: Path, in_features: int, out_features: int, flag: str = "--pca") -> PcaBasis:
    """Read a basis file and check it fits: mean (in_features,), components (out_features, in_features)."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(path, "no such PCA basis file", f"check {flag}, or leave it out to fit a basis")
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise DatasetError(path, f"not a readable .npz ({exc})", "pass a teacher/pca.npz written by cache-teacher")
    if "mean" not in arrays or "components" not in arrays:
        raise DatasetError(path, f"holds {sorted(arrays)}, a PCA basis needs 'mean' (F,) and 'components' (k, F)",
                           "pass a teacher/pca.npz written by cache-teacher")
    mean, comps = arrays["mean"], arrays["components"]
    if mean.shape != (in_features,) or comps.shape != (out_features, in_features):
        raise DatasetError(path, f"basis is mean {mean.shape}, components {comps.shape}; this model and these layers "
                                 f"need mean ({in_features},), components ({out_features}, {in_features})",
                           "use a basis fitted with the same model, --layers and --pca-dim")
    var = arrays.get("explained_variance", np.full(out_features, np.nan, np.float32))
    var = np.asarray(var, np.float32).reshape(out_features)
    return PcaBasis(mean.astype(np.float32), comps.astype(np.float32), var)


class CovarianceAccumulator:
    """Running float64 sum and scatter of (N, F) token batches, kept on their device."""

    def __init__(self, features: int, device: torch.device):
        self.features = features
        self.count = 0
        self.center: torch.Tensor | None = None
        self.sum = torch.zeros(features, dtype=torch.float64, device=device)
        self.scatter = torch.zeros(features, features, dtype=torch.float64, device=device)

    def add(self, tokens: torch.Tensor) -> None:
        """tokens: (N, F)."""
        x = tokens.to(self.sum.device, torch.float64)
        if self.center is None:
            self.center = x.mean(0)
        x = x - self.center
        self.sum += x.sum(0)
        self.scatter += x.T @ x
        self.count += x.shape[0]

    def basis(self, dim: int) -> PcaBasis:
        """The top-`dim` principal components of everything added."""
        if dim > self.features:
            raise TeacherError("--pca-dim", f"--pca-dim {dim} exceeds the {self.features} features of the chosen "
                                            f"layers; use at most {self.features} or add layers")
        if self.count < 2:
            raise TeacherError("--pca", f"the PCA sample has {self.count} token(s); the dataset needs keystep frames "
                                        f"to fit a basis, or pass one with --pca")
        mean_c = (self.sum / self.count).cpu().numpy()
        scatter = self.scatter.cpu().numpy()
        cov = (scatter - self.count * np.outer(mean_c, mean_c)) / (self.count - 1)
        cov = (cov + cov.T) / 2
        values, vectors = np.linalg.eigh(cov)
        order = np.argsort(values)[::-1][:dim]
        comps = vectors[:, order].T
        rows = np.arange(dim)
        comps *= np.sign(comps[rows, np.argmax(np.abs(comps), axis=1)])[:, None]
        mean = self.center.cpu().numpy() + mean_c
        return PcaBasis(mean.astype(np.float32), comps.astype(np.float32),
                        np.clip(values[order], 0, None).astype(np.float32))
