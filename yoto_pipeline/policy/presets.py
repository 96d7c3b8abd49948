"""Architecture presets per training profile.

The task spec's training profiles fix epochs, batch size, learning rate and point count; the network
size follows the profile's name: "paper" is the paper's (VN PointNet 4 layers x 128, Diffusion
Policy's U-Net 256-512-1024, one noise draw per observation; meant for a GPU), every other profile
gets the compact networks that DESIGN.md's CPU budget allows (VN hidden 32 without neighbours,
U-Net 32-64, 4 noise draws per encoder pass). The paper's encoder uses 8 neighbours in its
first layer (EquiBot's VN PointNet does): on the overfit test they halve the position error, at
a cost only a GPU absorbs at 1024 points.
"""
from __future__ import annotations

from .config import EncoderConfig, UNetConfig

PAPER = "paper"


def is_paper(profile_name: str) -> bool:
    return profile_name == PAPER


def vn_encoder(profile_name: str) -> EncoderConfig:
    if is_paper(profile_name):
        return EncoderConfig(kind="sim3_vn", hidden=128, layers=4, knn=8)
    return EncoderConfig(kind="sim3_vn", hidden=32, layers=4, knn=0)


def mlp_encoder(profile_name: str) -> EncoderConfig:
    # DP3's encoder is small at either scale: 64-128-256 per point, 64 out
    return EncoderConfig(kind="mlp", widths=(64, 128, 256), out_dim=64)


def unet(profile_name: str) -> UNetConfig:
    if is_paper(profile_name):
        return UNetConfig(down_dims=(256, 512, 1024), step_embed_dim=128, state_dim=64)
    # two levels, 32-64: measured against 32-64-128 on the overfit test (tests/test_policy_train.py,
    # 300 steps) 2.4 vs 1.5 mm mean keypose error, 2.5x faster training, and a traced plan (8 DDIM
    # steps, one CPU core) in ~6 ms instead of ~10 ms; its receptive field (~48 steps) covers the
    # 2K <= 32 keypose sequences and most of a 64-step dense trajectory
    return UNetConfig(down_dims=(32, 64), step_embed_dim=32, state_dim=32)


def noise_draws(profile_name: str) -> int:
    return 1 if is_paper(profile_name) else 4


def threads(profile_name: str) -> int | None:
    """Training threads. On the shared 2-core machine one thread is the safe choice: with 2, a step
    ran ~1.5x faster when the machine was idle but 5-10x slower whenever another process held a
    core (OpenMP workers spin at barriers while one of them is descheduled). The paper profile
    (a GPU machine) leaves torch's default."""
    return None if is_paper(profile_name) else 1
