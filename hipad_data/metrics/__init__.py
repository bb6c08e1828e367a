"""Metrics as pure array functions: detection (nuScenes), planning (open loop), closed loop (Bench2Drive)."""
