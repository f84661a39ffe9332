"""hissd: offline multi-task multi-agent RL with hierarchical common and task-specific skills."""

__version__ = "0.1.0"
