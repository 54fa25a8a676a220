"""Object recall onboard (thesis chapter 4): views, the PCA basis and the object memory.

numpy only: this is what the daemon loads and runs. The research comparison of the ten
techniques lives in :mod:`onboard.research`.
"""

__all__: list[str] = []
