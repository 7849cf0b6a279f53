"""The PyBullet simulation: world, wrist camera, arm, task scenes and scripted experts."""
import sys

from robots.native import native_output_silenced

# PyBullet printf's a build banner on import; library code should not print.
if "pybullet" not in sys.modules:
    with native_output_silenced((1, 2)):
        import pybullet  # noqa: F401
