"""devset4: an independent synthetic lettuce-bed world rendered by surfel splatting.

See ``README.md``. The public interface is in ``world.py``.
"""
