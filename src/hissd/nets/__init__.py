"""Shared Flax modules: entity embeddings, masked transformer, heads, monotonic mixer."""

from hissd.nets.modules import (
    MLP,
    AttentionMixer,
    EntityEmbedding,
    EntityTransformer,
    TransformerLayer,
    masked_mean,
)

__all__ = [
    "MLP",
    "AttentionMixer",
    "EntityEmbedding",
    "EntityTransformer",
    "TransformerLayer",
    "masked_mean",
]
