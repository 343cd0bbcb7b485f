"""Demonstration datasets: generation, atomic memmap storage, validation, K-means messages, segments."""

from .demos import (
    EPISODE_KEY,
    FORMAT_VERSION,
    DatasetError,
    config_of,
    demo_metadata,
    episode_lengths,
    generate_demos,
    load_demos,
    save_demos,
)
from .kmeans_comm import add_comm, kmeans, kmeans_messages, message_observation

__all__ = ["EPISODE_KEY", "FORMAT_VERSION", "DatasetError", "add_comm", "config_of", "demo_metadata",
           "episode_lengths", "generate_demos", "kmeans", "kmeans_messages", "load_demos",
           "message_observation", "save_demos"]
