"""The reference HiP-AD model in plain PyTorch (the ``[model]`` extra): configs, the network, decoding."""

from hipad_data.model.config import CONFIGS, PAPER_B2D, PAPER_NUSCENES, TINY, ModelConfig, get_config

__all__ = ["CONFIGS", "PAPER_B2D", "PAPER_NUSCENES", "TINY", "ModelConfig", "get_config"]
