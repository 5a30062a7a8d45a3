"""The depthsvc package's commands: `oda depth ...` (depth_cli) and `oda depthsvc` (service_cli)."""

from depthsvc.depth_cli import depth_app
from depthsvc.service_cli import depthsvc_app

__all__ = ["depth_app", "depthsvc_app"]
