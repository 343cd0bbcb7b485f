"""TorchRL ``LossModule``s of MixTURE: one loss per file, keys configurable with ``set_keys``."""

from mixture.objectives.bc import BCLoss
from mixture.objectives.discriminator import DiscriminatorLoss
from mixture.objectives.mim import MIMLoss
from mixture.objectives.mixture import MixTURELoss
from mixture.objectives.own_fire import OwnCellFireLoss
from mixture.objectives.ppo import PPOLoss

__all__ = ["BCLoss", "DiscriminatorLoss", "MIMLoss", "MixTURELoss", "OwnCellFireLoss", "PPOLoss"]
