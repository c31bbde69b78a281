"""A network of your own, as grasp_sim loads it: a ``factory(**arch_kwargs) -> (nn.Module, NetworkSpec)``.

The module maps ``N x C x H x W`` (C from the spec's modality: 1 depth, 3 rgb, 4 rgbd as [depth, r, g, b]) to four
``N x 1 x H x W`` maps: quality, cos 2θ, sin 2θ and width / ``spec.width_scale``. ``spec.name`` is this factory's
import path, so a checkpoint saved from it (``save_checkpoint``) can be rebuilt anywhere this module imports.
"""

from torch import nn

from grasp_sim.networks import NetworkSpec


class TinyGraspNet(nn.Module):
    """Three convolutions and four 1x1 heads: small enough to run in a test, too small to grasp well."""

    def __init__(self, input_channels: int = 1, channels: int = 8):
        super().__init__()
        self.body = nn.Sequential(
            nn.Conv2d(input_channels, channels, 5, padding=2),
            nn.ReLU(),
            nn.Conv2d(channels, channels, 5, padding=2),
            nn.ReLU(),
            nn.Conv2d(channels, channels, 3, padding=1),
            nn.ReLU(),
        )
        self.quality, self.cos, self.sin, self.width = (nn.Conv2d(channels, 1, 1) for _ in range(4))

    def forward(self, x):
        f = self.body(x)
        return self.quality(f), self.cos(f), self.sin(f), self.width(f)


def factory(channels: int = 8):
    spec = NetworkSpec(
        name="my_network:factory",  # how a checkpoint finds this factory again
        arch_kwargs={"channels": channels},
        modality="depth",
        input_size=224,
        width_scale=112.0,  # width map x 112 = jaw opening in input pixels
        mm_per_pixel=1.13 * 406 / 224,  # the scale of its training crops (here: the benchmark's workspace view)
        min_quality=0.05,  # chosen on a development seed, stored with the weights
    )
    return TinyGraspNet(input_channels=1, channels=channels), spec
