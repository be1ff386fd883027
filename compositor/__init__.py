"""rainify: physically based rain for real footage.

Garg, Krishnan & Nayar, "Material Based Splashing of Water Drops" (EGSR 2007) with the
rain streaks of Garg & Nayar (SIGGRAPH 2006).
"""

__version__ = "0.1.0"
