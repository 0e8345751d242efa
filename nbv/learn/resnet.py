"""A plain ResNet-101 and the frozen per-channel feature extractor of the MLP models.

The network is torchvision's ``resnet101`` re-written here: Bottleneck blocks
[3, 4, 23, 3], stride on the 3 x 3 convolution ("ResNet v1.5") and torchvision's
parameter names, so the state dict file of an ImageNet-trained torchvision
``resnet101`` (``resnet101-63fe2227.pth`` or ``resnet101-cd907fc2.pth`` from
download.pytorch.org/models/) loads with ``strict=True``. torchvision itself is not a
dependency: PyPI's torchvision 0.28.0 (the release paired with torch 2.13.0) is built
against torch's CUDA libraries and does not import beside the CPU build of torch the
project pins ("operator torchvision::nms does not exist").

The weights are a local file the user names in ``params.yaml``
(``train.mlp_weights_path``), or ``imagenet``: torchvision's own ImageNet file
(``IMAGENET_URL``), downloaded into torch's hub cache when the machine is online.
Without weights the MLP models are skipped with :class:`MissingWeights`; they are
never run with random weights. The only randomly initialised ResNet is the one the
tests build to check the loader.

Feature extraction (docs/method.md section 9, the paper's section 4.1): each 64 x 64 input
channel, values in [0, 1], is replicated to 3 channels, normalised with the ImageNet
mean and standard deviation, optionally resized (bilinear) to ``input_size``, and run
through the network up to the global average pool: 2048 features per channel. The
paper resizes every network's input to 64 x 64 and says nothing more, so the default
``input_size`` is 64 (the 64 x 64 channel as it is, a 2 x 2 final feature map); 224
is the resolution the ImageNet weights were trained at.
"""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

RESNET101_LAYERS = (3, 4, 23, 3)
FEATURE_DIM = 2048
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
IMAGENET = "imagenet"
IMAGENET_URL = "https://download.pytorch.org/models/resnet101-63fe2227.pth"
WEIGHTS_HELP = ("save torchvision's ImageNet resnet101 state dict (resnet101-63fe2227.pth or "
                "resnet101-cd907fc2.pth from https://download.pytorch.org/models/) on this "
                "machine and set train.mlp_weights_path in params.yaml to its path, or set it to "
                "'imagenet' to download it on a machine that is online")


class MissingWeights(Exception):
    """No ResNet-101 weights file was given: the MLP models are skipped, not faked."""


class WeightsError(ValueError):
    """The ResNet-101 weights file is missing, unreadable or of another network."""


# --------------------------------------------------------------------------- #
# The network (torchvision's layout and names)
# --------------------------------------------------------------------------- #
class Bottleneck(nn.Module):
    """1x1 -> 3x3 (stride here) -> 1x1 convolutions, each with batch norm, + shortcut."""

    expansion = 4

    def __init__(self, inplanes: int, planes: int, stride: int = 1,
                 downsample: nn.Module | None = None):
        super().__init__()
        self.conv1 = nn.Conv2d(inplanes, planes, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = nn.Conv2d(planes, planes, 3, stride=stride, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.conv3 = nn.Conv2d(planes, planes * self.expansion, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(planes * self.expansion)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = downsample

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.relu(self.bn2(self.conv2(out)))
        out = self.bn3(self.conv3(out))
        return self.relu(out + identity)


class ResNet(nn.Module):
    """Bottleneck ResNet with torchvision's parameter names (default: ResNet-101)."""

    def __init__(self, layers: tuple[int, int, int, int] = RESNET101_LAYERS,
                 num_classes: int = 1000):
        super().__init__()
        self.inplanes = 64
        self.conv1 = nn.Conv2d(3, 64, 7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, stride=2, padding=1)
        self.layer1 = self._make_layer(64, layers[0])
        self.layer2 = self._make_layer(128, layers[1], stride=2)
        self.layer3 = self._make_layer(256, layers[2], stride=2)
        self.layer4 = self._make_layer(512, layers[3], stride=2)
        self.avgpool = nn.AdaptiveAvgPool2d((1, 1))
        self.fc = nn.Linear(512 * Bottleneck.expansion, num_classes)
        for m in self.modules():  # torchvision's initialisation
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    def _make_layer(self, planes: int, blocks: int, stride: int = 1) -> nn.Sequential:
        out = planes * Bottleneck.expansion
        downsample = None
        if stride != 1 or self.inplanes != out:
            downsample = nn.Sequential(nn.Conv2d(self.inplanes, out, 1, stride=stride, bias=False),
                                       nn.BatchNorm2d(out))
        layers = [Bottleneck(self.inplanes, planes, stride, downsample)]
        self.inplanes = out
        layers += [Bottleneck(out, planes) for _ in range(1, blocks)]
        return nn.Sequential(*layers)

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) normalised images -> (B, 2048) globally pooled features."""
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))  # (B, 64, H/4, W/4)
        x = self.layer1(x)                                     # (B, 256, H/4, W/4)
        x = self.layer2(x)                                     # (B, 512, H/8, W/8)
        x = self.layer3(x)                                     # (B, 1024, H/16, W/16)
        x = self.layer4(x)                                     # (B, 2048, H/32, W/32)
        return torch.flatten(self.avgpool(x), 1)               # (B, 2048)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc(self.features(x))                       # (B, num_classes)


def resnet101() -> ResNet:
    """A randomly initialised ResNet-101 (for tests of the loader; never for features)."""
    return ResNet(RESNET101_LAYERS)


# --------------------------------------------------------------------------- #
# Weights
# --------------------------------------------------------------------------- #
def require_weights(weights_path: str | Path | None, who: str = "the MLP models") -> Path:
    """The weights file as a Path; MissingWeights if none is given, WeightsError if the
    named file does not exist."""
    if weights_path is None:
        raise MissingWeights(f"{who}: skipped: they need ImageNet ResNet-101 weights and "
                             f"train.mlp_weights_path is null; to train them, {WEIGHTS_HELP}")
    if str(weights_path) == IMAGENET:
        return imagenet_weights()
    path = Path(weights_path)
    if not path.is_file():
        raise WeightsError(f"{path}: ResNet-101 weights file not found "
                           f"(train.mlp_weights_path); {WEIGHTS_HELP}")
    return path


def imagenet_weights() -> Path:
    """torchvision's ImageNet resnet101 state dict in torch's hub cache
    (``$TORCH_HOME/hub/checkpoints``), downloaded once and checked against the hash in
    its name; WeightsError naming ``train.mlp_weights_path`` when it cannot be fetched."""
    name = IMAGENET_URL.rsplit("/", 1)[1]
    path = Path(torch.hub.get_dir()) / "checkpoints" / name
    if path.is_file():
        return path
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        torch.hub.download_url_to_file(IMAGENET_URL, str(path),
                                       hash_prefix=name.rsplit("-", 1)[1].split(".")[0],
                                       progress=True)
    except Exception as exc:  # noqa: BLE001 - offline, refused, truncated: one message
        raise WeightsError(f"train.mlp_weights_path: 'imagenet' downloads {IMAGENET_URL}, "
                           f"which failed on this machine ({type(exc).__name__}: {exc}); "
                           "download the file where you can and give its path instead") from None
    return path


def load_resnet101(weights_path: str | Path | None) -> ResNet:
    """ResNet-101 with the state dict in ``weights_path`` loaded strictly, in eval mode.

    The network is built on the meta device and the file's tensors are assigned to it,
    so no random initialisation happens. Raises MissingWeights when ``weights_path`` is
    None and WeightsError (naming the file) when it is missing, not a readable PyTorch
    file, or not a torchvision resnet101 state dict.
    """
    path = require_weights(weights_path)
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unreadable file gets the same message
        raise WeightsError(f"{path}: not a readable PyTorch weights file "
                           f"({type(exc).__name__}: {exc})") from None
    if isinstance(state, dict) and "state_dict" in state and isinstance(state["state_dict"], dict):
        state = state["state_dict"]
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise WeightsError(f"{path}: expected a state dict (name -> tensor) of torchvision's "
                           f"resnet101, got {type(state).__name__}")
    with torch.device("meta"):
        net = ResNet(RESNET101_LAYERS)
    expected = net.state_dict()
    missing = [k for k in expected if k not in state]
    unexpected = [k for k in state if k not in expected]
    wrong = [k for k in expected if k in state and state[k].shape != expected[k].shape]
    if missing or unexpected or wrong:
        parts = [f"{label} {names[:3]}{' ...' if len(names) > 3 else ''} ({len(names)})"
                 for label, names in (("missing", missing), ("unexpected", unexpected),
                                      ("wrong shape", wrong)) if names]
        raise WeightsError(f"{path}: not a torchvision resnet101 state dict: "
                           + "; ".join(parts))
    net.load_state_dict(state, strict=True, assign=True)
    return net.eval()


# --------------------------------------------------------------------------- #
# Feature extractor
# --------------------------------------------------------------------------- #
class ResNetFeatures(nn.Module):
    """Frozen per-channel ResNet features: (B, C, H, W) in [0, 1] -> (B, C * 2048).

    Every channel is replicated to RGB, ImageNet-normalised, resized (bilinear, only
    when ``input_size`` differs from H) and run through ``resnet`` up to its global
    average pool. The network is frozen: no gradients, and it stays in eval mode (its
    batch norm uses the ImageNet statistics) even when the enclosing model trains.
    """

    def __init__(self, resnet: ResNet, input_size: int):
        super().__init__()
        self.resnet = resnet
        self.input_size = input_size
        for p in self.resnet.parameters():
            p.requires_grad_(False)
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)
        self.resnet.eval()

    def train(self, mode: bool = True) -> "ResNetFeatures":
        super().train(mode)
        self.resnet.eval()  # frozen: batch norm keeps the ImageNet running statistics
        return self

    @torch.no_grad()
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        B, C, H, W = x.shape
        x = x.reshape(B * C, 1, H, W)                           # (B*C, 1, H, W)
        if (H, W) != (self.input_size, self.input_size):
            x = F.interpolate(x, size=(self.input_size, self.input_size), mode="bilinear",
                              align_corners=False)              # (B*C, 1, S, S)
        x = (x.expand(-1, 3, -1, -1) - self.mean) / self.std    # (B*C, 3, S, S)
        f = self.resnet.features(x)                             # (B*C, 2048)
        return f.reshape(B, C * FEATURE_DIM)                    # (B, C*2048)
