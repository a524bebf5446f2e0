"""DINOv3 teacher features (paper Sec. IV-B, V-A): the only part of echo_data that imports torch/transformers."""
from echo_data.teacher.config import ONE_PIXEL_SHIFTS, PAPER_LAYERS, TeacherConfig
from echo_data.teacher.errors import TeacherError
from echo_data.teacher.features import FeatureExtractor, check_config, feature_width, fit_basis, grid_size
from echo_data.teacher.model import Teacher, load_teacher
from echo_data.teacher.pca import PcaBasis, file_sha256, load_basis

__all__ = ["FeatureExtractor", "ONE_PIXEL_SHIFTS", "PAPER_LAYERS", "PcaBasis", "Teacher", "TeacherConfig",
           "TeacherError", "check_config", "feature_width", "file_sha256", "fit_basis", "grid_size", "load_basis",
           "load_teacher"]
