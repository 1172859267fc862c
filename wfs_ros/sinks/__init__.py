"""Optional outputs of the node besides ROS topics (currently: rerun)."""

from __future__ import annotations

from .rerun_sink import RerunSink, parse_rerun_mode

__all__ = ["RerunSink", "parse_rerun_mode"]
