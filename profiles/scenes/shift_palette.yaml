# Appearance-shift TEST family (issue 14; never used in training): the default warehouse
# layout and camera with a palette neither warehouse.yaml nor heldout.yaml uses as-is — plastic
# and painted pallets, dark epoxy floors, coloured markers, other liveries and clothing.
name: shift_palette
description: Default layout and camera; painted/plastic pallets, dark epoxy floors, coloured markers.
hall:
  upright_colours: [[0.8, 0.8, 0.8], [0.15, 0.45, 0.2]]
  beam_colours: [[0.2, 0.4, 0.8], [0.1, 0.1, 0.1]]
  wall_colours: [[0.45, 0.4, 0.35], [0.65, 0.3, 0.25]]
floor:
  colours: [[0.2, 0.3, 0.6], [0.55, 0.3, 0.25], [0.16, 0.16, 0.17]]
  lane_colours: [[0.15, 0.6, 0.25], [0.95, 0.5, 0.05]]
pallets:
  wood_colours: [[0.15, 0.3, 0.65], [0.1, 0.1, 0.1], [0.7, 0.15, 0.1], [0.35, 0.36, 0.38]]
  load_colours: [[0.92, 0.93, 0.95], [0.1, 0.1, 0.1], [0.2, 0.55, 0.3]]
persons:
  hivis_colours: [[0.4, 0.95, 0.2], [0.95, 0.3, 0.5]]
  clothing_colours: [[0.2, 0.4, 0.8], [0.6, 0.5, 0.35], [0.5, 0.1, 0.5]]
forklifts:
  liveries: [[0.1, 0.1, 0.12], [0.85, 0.85, 0.9], [0.5, 0.1, 0.6]]
markers:
  paint_colours: [[0.95, 0.85, 0.1], [0.85, 0.15, 0.1], [0.15, 0.35, 0.85]]
clutter:
  colours: [[0.9, 0.9, 0.9], [0.8, 0.7, 0.1], [0.5, 0.2, 0.5]]
