"""The 3-D scene: a mission's state drawn as viser nodes (`scene`), its legend, meshes, colours
and the panels that explain it."""
