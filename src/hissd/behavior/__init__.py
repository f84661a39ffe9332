"""Behaviour policies: the online learner that makes the offline data, and collection."""
