"""Views of a replay: the Rerun recording (:mod:`.rerun`, the only module importing ``rerun`` with :mod:`.live`, its
live stream to viewers), the pure choice of its time series (:mod:`.series`), and the Foxglove layouts
(:mod:`.foxglove_layout`). Import :mod:`pipeline.viz.rerun` or :mod:`pipeline.viz.live` explicitly (they load
rerun-sdk); the viewer addresses below do not."""

DEFAULT_GRPC_PORT = 9876  # Rerun's: a viewer started with `rerun` listens there
DEFAULT_WEB_PORT = 9090  # Rerun's web viewer
DEFAULT_URL = f"rerun+http://127.0.0.1:{DEFAULT_GRPC_PORT}/proxy"  # the local viewer's gRPC proxy

__all__ = ["DEFAULT_GRPC_PORT", "DEFAULT_URL", "DEFAULT_WEB_PORT"]
