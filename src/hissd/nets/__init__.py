"""Shared Flax modules: entity embeddings, masked transformer, observation encoder,
heads, monotonic mixer."""

from hissd.nets.modules import (
    MLP,
    AttentionMixer,
    EntityActionHead,
    EntityEmbedding,
    EntityTransformer,
    ObservationEncoder,
    RecurrentEntityEncoder,
    TransformerLayer,
    masked_mean,
)

__all__ = [
    "MLP",
    "AttentionMixer",
    "EntityActionHead",
    "EntityEmbedding",
    "EntityTransformer",
    "ObservationEncoder",
    "RecurrentEntityEncoder",
    "TransformerLayer",
    "masked_mean",
]
