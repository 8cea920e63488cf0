"""The waypoint network: a small CNN over the RGB image plus a head over (goal, v, omega).

    features = encoder(image)                                  # once per image  [B, FEATURES]
    waypoint = head(features, goal_x, goal_y, v, omega)        # per state       [B, 3]

Image: uint8 [B, H, W, 3] at the size it was trained on (stored in the weights as `image_hw`),
scaled to [-0.5, 0.5]. Goal in the robot frame (m, x ahead, y left). Output: the waypoint
(x, y, theta) in the robot frame (m, m, rad).
"""

from __future__ import annotations

import torch
from torch import nn

from .architecture import EXTRA, FEATURES, OUTPUTS  # noqa: F401  (OUTPUTS: imported from here)


class WaypointNet(nn.Module):
    def __init__(self, image_hw: tuple[int, int] = (64, 64), v_max: float = 0.6, omega_max: float = 1.1):
        super().__init__()
        self.register_buffer("image_hw", torch.tensor(list(image_hw), dtype=torch.int64))
        self.register_buffer("scales", torch.tensor([v_max, omega_max], dtype=torch.float32))
        self.encoder = nn.Sequential(
            nn.Conv2d(3, 12, 5, stride=2, padding=2), nn.ReLU(),
            nn.Conv2d(12, 24, 3, stride=2, padding=1), nn.ReLU(),
            nn.Conv2d(24, 32, 3, stride=2, padding=1), nn.ReLU(),
            nn.Conv2d(32, 32, 3, stride=2, padding=1), nn.ReLU(),
            nn.AdaptiveAvgPool2d((4, 4)), nn.Flatten(),
            nn.Linear(32 * 16, FEATURES), nn.ReLU(),
        )
        self.head = nn.Sequential(
            nn.Linear(FEATURES + EXTRA, 96), nn.ReLU(),
            nn.Linear(96, 64), nn.ReLU(),
            nn.Linear(64, 3),
        )

    def encode(self, images: torch.Tensor) -> torch.Tensor:
        """uint8 or float images [B, H, W, 3] (0-255) -> features [B, FEATURES]."""
        x = images.float().permute(0, 3, 1, 2) / 255.0 - 0.5
        return self.encoder(x)

    def extra(self, goal_xy: torch.Tensor, v: torch.Tensor, omega: torch.Tensor) -> torch.Tensor:
        d = torch.clamp(torch.linalg.norm(goal_xy, dim=1, keepdim=True), min=1e-6)
        return torch.cat([goal_xy / 5.0, goal_xy / d, (v / self.scales[0])[:, None], (omega / self.scales[1])[:, None]], 1)

    def waypoint(self, features: torch.Tensor, goal_xy: torch.Tensor, v: torch.Tensor, omega: torch.Tensor) -> torch.Tensor:
        """features [B, F], goal [B, 2] (robot frame), v [B], omega [B] -> waypoint [B, 3]."""
        return self.head(torch.cat([features, self.extra(goal_xy, v, omega)], 1))

    def forward(self, images, goal_xy, v, omega):
        return self.waypoint(self.encode(images), goal_xy, v, omega)
