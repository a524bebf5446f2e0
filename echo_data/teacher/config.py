"""What determines the cached teacher features, with the paper's values (Sec. V-A, "Encoder pretraining")."""
from __future__ import annotations

from dataclasses import dataclass

PAPER_LAYERS = (6, 12, 18, 24)
# The shifted copies the features are averaged over, (dy, dx) pixels at the model resolution.
ONE_PIXEL_SHIFTS = ((0, 0), (0, 1), (1, 0), (1, 1))


@dataclass(frozen=True)
class TeacherConfig:
    """layers: 1-based transformer blocks whose outputs are concatenated (ViT-L/16 has 24).
    pca_dim: feature dims after the PCA projection. image_size: square model input, pixels (grid = image_size / 16).
    shifts: (dy, dx) image shifts whose features are averaged. layer_norm_eps: of the per-token LayerNorm.
    pca_max_frames / pca_tokens_per_frame / pca_seed: the seeded token sample the PCA basis is fitted on.
    """

    layers: tuple[int, ...] = PAPER_LAYERS
    pca_dim: int = 256
    image_size: int = 256
    shifts: tuple[tuple[int, int], ...] = ONE_PIXEL_SHIFTS
    layer_norm_eps: float = 1e-5
    pca_max_frames: int = 1024
    pca_tokens_per_frame: int = 64
    pca_seed: int = 0

    def __post_init__(self):
        object.__setattr__(self, "layers", tuple(int(v) for v in self.layers))
        object.__setattr__(self, "shifts", tuple((int(dy), int(dx)) for dy, dx in self.shifts))
        if not self.layers:
            raise ValueError("--layers needs at least one layer, e.g. 6,12,18,24")
        if len(set(self.layers)) != len(self.layers):
            raise ValueError(f"--layers lists a layer twice: {','.join(map(str, self.layers))}")
        if self.pca_dim < 1:
            raise ValueError(f"--pca-dim must be >= 1, got {self.pca_dim}")
        if self.image_size < 1:
            raise ValueError(f"--image-size must be >= 1, got {self.image_size}")
        size = self.image_size
        if not self.shifts or any(not (0 <= dy < size and 0 <= dx < size) for dy, dx in self.shifts):
            raise ValueError(f"shifts must be non-negative pixel offsets smaller than the image, got {self.shifts}")
        if self.pca_max_frames < 1 or self.pca_tokens_per_frame < 1:
            raise ValueError("the PCA sample needs at least one frame and one token per frame")
