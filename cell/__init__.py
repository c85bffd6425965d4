"""Image-based visual servoing cell for an ABB IRB 1200 (Krishnan & Sankar 2022)."""

__version__ = "0.1.0"
