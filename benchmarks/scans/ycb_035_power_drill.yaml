# The YCB power drill (CC BY 4.0; the scan converted by vikashplus/YCB_sim, Apache-2.0), read
# from ../shared/reference/meshes/ (not copied into the project). Regions annotated by looking
# at renders of the mesh (mesh frame, metres).
tool: drill
mesh: ../../../shared/reference/meshes/ycb_035_power_drill/035_power_drill_converted_from_msh.obj
fraction: 0.5
regions:
  # the black trigger under the motor housing, in front of the grip (the chuck's side, -x):
  # the centroid of the mesh faces of the trigger's patch in the texture (its dark pixels;
  # x -0.063 … -0.041, y 0.017 … 0.043, z 0.015 … 0.032), a radius holding 94 % of them.
  # (Until 2026-12-18 this anchor was [-0.002, 0.012, 0.028], radius 0.012: the grip's top
  # behind the trigger, 5 cm from it.)
  press: {anchor: [-0.051, 0.031, 0.024], normal: [-1.0, 0.0, 0.0], radius: 0.015, finger: index}
  # the handle's front below the trigger, where the fingers wrap it
  hold: {anchor: [0.01, -0.015, 0.028], normal: [-1.0, 0.0, 0.0], radius: 0.028, finger: index}
