"""The simulation tests share the capture tests' scene and espeak fixtures."""

from tests.capture.conftest import espeak_cache, say, scene  # noqa: F401
