# The YCB power drill (CC BY 4.0; the scan converted by vikashplus/YCB_sim, Apache-2.0), read
# from ../shared/reference/meshes/ (not copied into the project). Regions annotated by looking
# at renders of the mesh (mesh frame, metres).
tool: drill
mesh: ../../../shared/reference/meshes/ycb_035_power_drill/035_power_drill_converted_from_msh.obj
fraction: 0.5
regions:
  # the orange trigger under the motor housing, on the handle's front (the chuck's side, -x)
  press: {anchor: [-0.002, 0.012, 0.028], normal: [-1.0, 0.0, 0.0], radius: 0.012, finger: index}
  # the handle's front below the trigger, where the fingers wrap it
  hold: {anchor: [0.01, -0.015, 0.028], normal: [-1.0, 0.0, 0.0], radius: 0.028, finger: index}
