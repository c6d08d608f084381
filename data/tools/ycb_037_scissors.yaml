# The YCB scissors (CC BY 4.0), the 2,000-face mesh of ../shared/real_adapt/ycb_meshes_light/
# (not copied; no texture). Region annotated by looking at the mesh's top view (mesh frame,
# metres; lying flat, the blades towards +y), by the project's scissors region: a loop's ring.
tool: scissors
mesh: ../../../shared/real_adapt/ycb_meshes_light/037_scissors/textured_simple_2000.obj
units: m
colour: [0.3, 0.3, 0.32]  # for the renderer: the mesh has no texture (a dark grey)
regions:
  # the larger loop's outer ring (x 0 … 0.04, y −0.075 … −0.02), its top face
  grip: {anchor: [0.036, -0.045, 0.006], normal: [0.0, 0.0, 1.0], radius: 0.012, finger: thumb}
