"""Object recall onboard (thesis chapter 4): views, the PCA basis and the object memory.

numpy only: this is what the daemon loads and runs, with the recall error E(t) of §4.6
(``metric``) that the model card reports. The research comparison of the ten techniques
lives in :mod:`onboard.research`, which imports this package and is never imported by it.
"""

__all__: list[str] = []
