"""Bench2Drive clip folders (``anno/*.json.gz``, camera folders, ``Town<NN>_HD_map.npz``) -> clips."""

from hipad_data.converters.bench2drive.clip_folder import ClipUnit, convert, list_units

__all__ = ["ClipUnit", "convert", "list_units"]
