# The YCB mug (CC BY 4.0), the 2,000-face mesh of ../shared/real_adapt/ycb_meshes_light/ (not
# copied; no texture). Regions annotated by looking at the mesh's top and side views (mesh
# frame, metres; z up, the handle towards +x), by the project's cup region: the outer wall.
tool: cup
mesh: ../../../shared/real_adapt/ycb_meshes_light/025_mug/textured_simple_2000.obj
units: m
colour: [0.72, 0.14, 0.1]  # for the renderer: the mesh has no texture (the mug is red)
regions:
  # the outer wall at mid height, on the side away from the handle's axis (−y)
  hold: {anchor: [0.0, -0.046, 0.0], normal: [0.0, -1.0, 0.0], radius: 0.03, finger: index}
