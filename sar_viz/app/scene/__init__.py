"""The 3-D scene: a mission's state drawn as viser nodes, and the panels that explain it.

`scene.MissionScene` composes one layer per group of nodes (`terrain`, `candidates`, `robots`,
`subjects`, `zones`, `selection`), merges their labels (`labels`) and frames the map (`camera`);
`geometry` holds the pure numpy shapes, `meshes` the robots' meshes, `colors` and `legend` the
colour maps and their legend, `panels` and `automaton_svg` the GUI beside the scene."""
