# The YCB mustard bottle (CC BY 4.0), the 2,000-face mesh of ../shared/real_adapt/ycb_meshes_light/
# (not copied into the project; no texture: a known tool for registration, not for rendering).
# Regions annotated by looking at the mesh's side views (mesh frame, metres; z up, the wide
# side along x), by the project's bottle regions (gaafdex_core/data/synth/tools.py).
tool: bottle
mesh: ../../../shared/real_adapt/ycb_meshes_light/006_mustard_bottle/textured_simple_2000.obj
units: m
colour: [0.93, 0.78, 0.12]  # for the renderer: the mesh has no texture (the bottle is yellow)
regions:
  # the cap's side, below the nozzle (the cap spans z 0.085 … 0.108)
  open: {anchor: [0.018, 0.0, 0.095], normal: [1.0, 0.0, 0.0], radius: 0.014, finger: thumb}
  # the body's wide side at mid height
  hold: {anchor: [0.047, 0.0, -0.01], normal: [1.0, 0.0, 0.0], radius: 0.035, finger: index}
