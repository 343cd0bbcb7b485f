"""mixture: TorchRL-native multi-agent apprenticeship learning with learned communication (MixTURE)."""

__version__ = "0.1.0"
