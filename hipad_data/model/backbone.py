"""ResNet (mmdet "pytorch" style = torchvision v1.5) with torchvision's parameter names, outputs C2..C5.

The stride sits on the 3x3 conv of the first bottleneck of a stage; the stem is a 7x7/2 conv, BN, ReLU and a 3x3/2
max-pool. No fc. BatchNorm is plain and trainable (``frozen_stages=-1``, ``norm_eval=False``), so
``torchvision.models.resnet50`` weights (``resnet50-19c8e357.pth`` converted to safetensors) load by name.
"""

from __future__ import annotations

import torch
from torch import nn


class Bottleneck(nn.Module):
    """1x1 -> 3x3 (stride) -> 1x1 (x4 channels) with an identity or a 1x1/BN ``downsample`` shortcut.

    Input (N, in_ch, H, W) -> (N, 4 * width, H / stride, W / stride)."""

    expansion = 4

    def __init__(self, in_ch: int, width: int, stride: int) -> None:
        super().__init__()
        out_ch = width * self.expansion
        self.conv1 = nn.Conv2d(in_ch, width, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(width)
        self.conv2 = nn.Conv2d(width, width, 3, stride=stride, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(width)
        self.conv3 = nn.Conv2d(width, out_ch, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(out_ch)
        self.relu = nn.ReLU(inplace=True)
        self.downsample: nn.Module | None = None
        if stride != 1 or in_ch != out_ch:
            self.downsample = nn.Sequential(nn.Conv2d(in_ch, out_ch, 1, stride=stride, bias=False),
                                            nn.BatchNorm2d(out_ch))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(N, in_ch, H, W) -> (N, 4 * width, H', W')."""
        identity = x if self.downsample is None else self.downsample(x)
        y = self.relu(self.bn1(self.conv1(x)))
        y = self.relu(self.bn2(self.conv2(y)))
        y = self.bn3(self.conv3(y))
        return self.relu(y + identity)


class ResNet(nn.Module):
    """ResNet trunk: ``depths`` bottlenecks per stage ((3, 4, 6, 3) = ResNet-50), stage widths ``width * 2**i``.

    ``forward``: images (N, 3, H, W) -> [C2, C3, C4, C5], strides 4, 8, 16, 32, channels ``4 * width * 2**i``."""

    def __init__(self, depths: tuple[int, ...] = (3, 4, 6, 3), width: int = 64) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(3, width, 7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(width)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, stride=2, padding=1)
        in_ch = width
        for i, depth in enumerate(depths):
            w = width * 2**i
            blocks = [Bottleneck(in_ch if b == 0 else w * 4, w, (1 if i == 0 else 2) if b == 0 else 1)
                      for b in range(depth)]
            self.add_module(f"layer{i + 1}", nn.Sequential(*blocks))
            in_ch = w * 4
        self.num_stages = len(depths)

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        """(N, 3, H, W) normalised RGB -> the stage outputs C2..C5."""
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        outs = []
        for i in range(self.num_stages):
            x = getattr(self, f"layer{i + 1}")(x)
            outs.append(x)
        return outs
