"""Clearing obstructions: the planning problem of thesis §3.1.

A swarm exploring a man-made area finds a frontier blocked by a collection of objects;
a subset of the robots must push them until a path to the far side opens. This package
holds the parts of that problem that do not depend on the search algorithm:

- ``arena`` and ``footprint``: the 2D map of an obstruction (the arena, and the objects
  projected to the ground);
- ``utility``: the widest-path state utility width_min / width_robot, and reachability
  of approach poses; ``drawing``: their pictures.
"""

__all__: list[str] = []
