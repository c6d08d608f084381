<?xml version="1.0"?>
<!-- The Inspire right hand (6 actuated joints, 6 mimic joints) in primitive geometry only.
     Joint names, origins, axes, limits and mimic relations are those of the real hand
     (Unitree avp_teleoperate's inspire_hand_right.urdf); every shape is our own.
     Frame of R_hand_base_link: fingers along -y, palm facing -x, fingers spread along z
     (index z=-0.032 ... pinky z=+0.025), knuckles 0.137 m from the root. Units: metres. -->
<robot name="inspire_hand_right">
  <material name="shell"><color rgba="0.82 0.83 0.86 1"/></material>
  <material name="dark"><color rgba="0.25 0.26 0.29 1"/></material>
  <material name="finger"><color rgba="0.93 0.93 0.95 1"/></material>
  <material name="tip_thumb"><color rgba="0.90 0.20 0.20 1"/></material>
  <material name="tip_index"><color rgba="0.20 0.75 0.30 1"/></material>
  <material name="tip_middle"><color rgba="0.20 0.40 0.90 1"/></material>
  <material name="tip_ring"><color rgba="0.10 0.80 0.85 1"/></material>
  <material name="tip_pinky"><color rgba="0.95 0.75 0.20 1"/></material>
  <link name="R_hand_base_link">
    <visual>
      <origin xyz="0.00000 -0.07500 -0.00350" rpy="0 0 0"/>
      <geometry><box size="0.026 0.118 0.074"/></geometry>
      <material name="shell"/>
    </visual>
    <visual>
      <origin xyz="0.00000 -0.00900 0.00000" rpy="0 1.57080 -1.57080"/>
      <geometry><cylinder radius="0.024" length="0.01800"/></geometry>
      <material name="dark"/>
    </visual>
    <visual>
      <origin xyz="-0.00600 -0.13000 -0.00350" rpy="0 0 0"/>
      <geometry><box size="0.02 0.02 0.072"/></geometry>
      <material name="shell"/>
    </visual>
    <collision>
      <origin xyz="0.00000 -0.07500 -0.00350" rpy="0 0 0"/>
      <geometry><box size="0.026 0.118 0.074"/></geometry>
    </collision>
    <collision>
      <origin xyz="0.00000 -0.00900 0.00000" rpy="0 1.57080 -1.57080"/>
      <geometry><cylinder radius="0.024" length="0.01800"/></geometry>
    </collision>
    <collision>
      <origin xyz="-0.00600 -0.13000 -0.00350" rpy="0 0 0"/>
      <geometry><box size="0.02 0.02 0.072"/></geometry>
    </collision>
  </link>
  <link name="R_thumb_proximal_base">
    <visual>
      <origin xyz="-0.00500 0.00100 -0.00800" rpy="0 0 0"/>
      <geometry><sphere radius="0.009"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="-0.00500 0.00100 -0.00800" rpy="0 0 0"/>
      <geometry><sphere radius="0.009"/></geometry>
    </collision>
  </link>
  <joint name="R_thumb_proximal_yaw_joint" type="revolute">
    <origin xyz="-0.01696 -0.0691 -0.02045" rpy="1.5708 -1.5708 0"/>
    <parent link="R_hand_base_link"/>
    <child link="R_thumb_proximal_base"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-0.1" upper="1.3" effort="1" velocity="0.5"/>
  </joint>
  <link name="R_thumb_proximal">
    <visual>
      <origin xyz="0.02203 0.01728 -0.00600" rpy="0 1.57080 0.66494"/>
      <geometry><cylinder radius="0.0095" length="0.05600"/></geometry>
      <material name="finger"/>
    </visual>
    <collision>
      <origin xyz="0.02203 0.01728 -0.00600" rpy="0 1.57080 0.66494"/>
      <geometry><cylinder radius="0.0095" length="0.05600"/></geometry>
    </collision>
  </link>
  <joint name="R_thumb_proximal_pitch_joint" type="revolute">
    <origin xyz="-0.0088099 0.010892 -0.00925" rpy="1.5708 0 2.8587"/>
    <parent link="R_thumb_proximal_base"/>
    <child link="R_thumb_proximal"/>
    <axis xyz="0 0 1"/>
    <limit lower="0.0" upper="0.5" effort="1" velocity="0.5"/>
  </joint>
  <link name="R_thumb_intermediate">
    <visual>
      <origin xyz="0.01012 0.00508 -0.00600" rpy="0 1.57080 0.46491"/>
      <geometry><cylinder radius="0.0085" length="0.02265"/></geometry>
      <material name="finger"/>
    </visual>
    <collision>
      <origin xyz="0.01012 0.00508 -0.00600" rpy="0 1.57080 0.46491"/>
      <geometry><cylinder radius="0.0085" length="0.02265"/></geometry>
    </collision>
  </link>
  <joint name="R_thumb_intermediate_joint" type="revolute">
    <origin xyz="0.04407 0.034553 -0.0008" rpy="0 0 0"/>
    <parent link="R_thumb_proximal"/>
    <child link="R_thumb_intermediate"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="0.8" effort="1" velocity="0.5"/>
    <mimic joint="R_thumb_proximal_pitch_joint" multiplier="1.6" offset="0"/>
  </joint>
  <link name="R_thumb_distal">
    <visual>
      <origin xyz="0.00525 0.00450 -0.00550" rpy="0 1.49861 0.70863"/>
      <geometry><cylinder radius="0.008" length="0.01387"/></geometry>
      <material name="finger"/>
    </visual>
    <visual>
      <origin xyz="0.01050 0.00900 -0.00500" rpy="0 0 0"/>
      <geometry><sphere radius="0.008"/></geometry>
      <material name="finger"/>
    </visual>
    <collision>
      <origin xyz="0.00525 0.00450 -0.00550" rpy="0 1.49861 0.70863"/>
      <geometry><cylinder radius="0.008" length="0.01387"/></geometry>
    </collision>
    <collision>
      <origin xyz="0.01050 0.00900 -0.00500" rpy="0 0 0"/>
      <geometry><sphere radius="0.008"/></geometry>
    </collision>
  </link>
  <joint name="R_thumb_distal_joint" type="revolute">
    <origin xyz="0.020248 0.010156 -0.0012" rpy="0 0 0"/>
    <parent link="R_thumb_intermediate"/>
    <child link="R_thumb_distal"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="1.2" effort="1" velocity="0.5"/>
    <mimic joint="R_thumb_proximal_pitch_joint" multiplier="2.4" offset="0"/>
  </joint>
  <link name="R_thumb_tip">
    <visual>
      <origin xyz="0.00000 0.00000 0.00000" rpy="0 0 0"/>
      <geometry><sphere radius="0.004"/></geometry>
      <material name="tip_thumb"/>
    </visual>
  </link>
  <joint name="R_thumb_tip_joint" type="fixed">
    <origin xyz="0.015 0.013 -0.004" rpy="0 0 0"/>
    <parent link="R_thumb_distal"/>
    <child link="R_thumb_tip"/>
  </joint>
  <link name="R_index_proximal">
    <visual>
      <origin xyz="-0.00131 0.01601 -0.00500" rpy="0 1.57080 1.65223"/>
      <geometry><cylinder radius="0.0082" length="0.03213"/></geometry>
      <material name="finger"/>
    </visual>
    <visual>
      <origin xyz="0.00000 0.00000 -0.00500" rpy="0 0 0"/>
      <geometry><sphere radius="0.0082"/></geometry>
      <material name="finger"/>
    </visual>
    <collision>
      <origin xyz="-0.00131 0.01601 -0.00500" rpy="0 1.57080 1.65223"/>
      <geometry><cylinder radius="0.0082" length="0.03213"/></geometry>
    </collision>
    <collision>
      <origin xyz="0.00000 0.00000 -0.00500" rpy="0 0 0"/>
      <geometry><sphere radius="0.0082"/></geometry>
    </collision>
  </link>
  <joint name="R_index_proximal_joint" type="revolute">
    <origin xyz="0.00028533 -0.13653 -0.032268" rpy="-3.1067 0 0"/>
    <parent link="R_hand_base_link"/>
    <child link="R_index_proximal"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="1.7" effort="1" velocity="0.5"/>
  </joint>
  <link name="R_index_intermediate">
    <visual>
      <origin xyz="0.00000 0.00000 -0.00500" rpy="0 0 0"/>
      <geometry><sphere radius="0.00779"/></geometry>
      <material name="finger"/>
    </visual>
    <visual>
      <origin xyz="-0.00213 0.01631 -0.00500" rpy="0 1.57080 1.70035"/>
      <geometry><cylinder radius="0.007544000000000001" length="0.03290"/></geometry>
      <material name="finger"/>
    </visual>
    <visual>
      <origin xyz="-0.00425 0.03262 -0.00500" rpy="0 0 0"/>
      <geometry><sphere radius="0.007544000000000001"/></geometry>
      <material name="finger"/>
    </visual>
    <collision>
      <origin xyz="0.00000 0.00000 -0.00500" rpy="0 0 0"/>
      <geometry><sphere radius="0.00779"/></geometry>
    </collision>
    <collision>
      <origin xyz="-0.00213 0.01631 -0.00500" rpy="0 1.57080 1.70035"/>
      <geometry><cylinder radius="0.007544000000000001" length="0.03290"/></geometry>
    </collision>
    <collision>
      <origin xyz="-0.00425 0.03262 -0.00500" rpy="0 0 0"/>
      <geometry><sphere radius="0.007544000000000001"/></geometry>
    </collision>
  </link>
  <joint name="R_index_intermediate_joint" type="revolute">
    <origin xyz="-0.0026138 0.032026 -0.001" rpy="0 0 0"/>
    <parent link="R_index_proximal"/>
    <child link="R_index_intermediate"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="1.7" effort="1" velocity="0.5"/>
    <mimic joint="R_index_proximal_joint" multiplier="1" offset="0"/>
  </joint>
  <link name="R_index_tip">
    <visual>
      <origin xyz="0.00000 0.00000 0.00000" rpy="0 0 0"/>
      <geometry><sphere radius="0.004"/></geometry>
      <material name="tip_index"/>
    </visual>
  </link>
  <joint name="R_index_tip_joint" type="fixed">
    <origin xyz="-0.005 0.04 -0.004" rpy="0 0 0"/>
    <parent link="R_index_intermediate"/>
    <child link="R_index_tip"/>
  </joint>
  <link name="R_middle_proximal">
    <visual>
      <origin xyz="-0.00121 0.01602 -0.00500" rpy="0 1.57080 1.64627"/>
      <geometry><cylinder radius="0.0082" length="0.03213"/></geometry>
      <material name="finger"/>
    </visual>
    <visual>
      <origin xyz="0.00000 0.00000 -0.00500" rpy="0 0 0"/>
      <geometry><sphere radius="0.0082"/></geometry>
      <material name="finger"/>
    </visual>
    <collision>
      <origin xyz="-0.00121 0.01602 -0.00500" rpy="0 1.57080 1.64627"/>
      <geometry><cylinder radius="0.0082" length="0.03213"/></geometry>
    </collision>
    <collision>
      <origin xyz="0.00000 0.00000 -0.00500" rpy="0 0 0"/>
      <geometry><sphere radius="0.0082"/></geometry>
    </collision>
  </link>
  <joint name="R_middle_proximal_joint" type="revolute">
    <origin xyz="0.00028533 -0.1371 -0.01295" rpy="-3.1416 0 0"/>
    <parent link="R_hand_base_link"/>
    <child link="R_middle_proximal"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="1.7" effort="1" velocity="0.5"/>
  </joint>
  <link name="R_middle_intermediate">
    <visual>
      <origin xyz="0.00000 0.00000 -0.00500" rpy="0 0 0"/>
      <geometry><sphere radius="0.00779"/></geometry>
      <material name="finger"/>
    </visual>
    <visual>
      <origin xyz="-0.00213 0.01881 -0.00500" rpy="0 1.57080 1.68329"/>
      <geometry><cylinder radius="0.007544000000000001" length="0.03786"/></geometry>
      <material name="finger"/>
    </visual>
    <visual>
      <origin xyz="-0.00425 0.03762 -0.00500" rpy="0 0 0"/>
      <geometry><sphere radius="0.007544000000000001"/></geometry>
      <material name="finger"/>
    </visual>
    <collision>
      <origin xyz="0.00000 0.00000 -0.00500" rpy="0 0 0"/>
      <geometry><sphere radius="0.00779"/></geometry>
    </collision>
    <collision>
      <origin xyz="-0.00213 0.01881 -0.00500" rpy="0 1.57080 1.68329"/>
      <geometry><cylinder radius="0.007544000000000001" length="0.03786"/></geometry>
    </collision>
    <collision>
      <origin xyz="-0.00425 0.03762 -0.00500" rpy="0 0 0"/>
      <geometry><sphere radius="0.007544000000000001"/></geometry>
    </collision>
  </link>
  <joint name="R_middle_intermediate_joint" type="revolute">
    <origin xyz="-0.0024229 0.032041 -0.001" rpy="0 0 0"/>
    <parent link="R_middle_proximal"/>
    <child link="R_middle_intermediate"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="1.7" effort="1" velocity="0.5"/>
    <mimic joint="R_middle_proximal_joint" multiplier="1" offset="0"/>
  </joint>
  <link name="R_middle_tip">
    <visual>
      <origin xyz="0.00000 0.00000 0.00000" rpy="0 0 0"/>
      <geometry><sphere radius="0.004"/></geometry>
      <material name="tip_middle"/>
    </visual>
  </link>
  <joint name="R_middle_tip_joint" type="fixed">
    <origin xyz="-0.005 0.045 -0.004" rpy="0 0 0"/>
    <parent link="R_middle_intermediate"/>
    <child link="R_middle_tip"/>
  </joint>
  <link name="R_ring_proximal">
    <visual>
      <origin xyz="-0.00121 0.01602 -0.00500" rpy="0 1.57080 1.64627"/>
      <geometry><cylinder radius="0.0082" length="0.03213"/></geometry>
      <material name="finger"/>
    </visual>
    <visual>
      <origin xyz="0.00000 0.00000 -0.00500" rpy="0 0 0"/>
      <geometry><sphere radius="0.0082"/></geometry>
      <material name="finger"/>
    </visual>
    <collision>
      <origin xyz="-0.00121 0.01602 -0.00500" rpy="0 1.57080 1.64627"/>
      <geometry><cylinder radius="0.0082" length="0.03213"/></geometry>
    </collision>
    <collision>
      <origin xyz="0.00000 0.00000 -0.00500" rpy="0 0 0"/>
      <geometry><sphere radius="0.0082"/></geometry>
    </collision>
  </link>
  <joint name="R_ring_proximal_joint" type="revolute">
    <origin xyz="0.00028533 -0.13691 0.0062872" rpy="3.0892 0 0"/>
    <parent link="R_hand_base_link"/>
    <child link="R_ring_proximal"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="1.7" effort="1" velocity="0.5"/>
  </joint>
  <link name="R_ring_intermediate">
    <visual>
      <origin xyz="0.00000 0.00000 -0.00500" rpy="0 0 0"/>
      <geometry><sphere radius="0.00779"/></geometry>
      <material name="finger"/>
    </visual>
    <visual>
      <origin xyz="-0.00085 0.01631 -0.00500" rpy="0 1.57080 1.62286"/>
      <geometry><cylinder radius="0.007544000000000001" length="0.03266"/></geometry>
      <material name="finger"/>
    </visual>
    <visual>
      <origin xyz="-0.00170 0.03262 -0.00500" rpy="0 0 0"/>
      <geometry><sphere radius="0.007544000000000001"/></geometry>
      <material name="finger"/>
    </visual>
    <collision>
      <origin xyz="0.00000 0.00000 -0.00500" rpy="0 0 0"/>
      <geometry><sphere radius="0.00779"/></geometry>
    </collision>
    <collision>
      <origin xyz="-0.00085 0.01631 -0.00500" rpy="0 1.57080 1.62286"/>
      <geometry><cylinder radius="0.007544000000000001" length="0.03266"/></geometry>
    </collision>
    <collision>
      <origin xyz="-0.00170 0.03262 -0.00500" rpy="0 0 0"/>
      <geometry><sphere radius="0.007544000000000001"/></geometry>
    </collision>
  </link>
  <joint name="R_ring_intermediate_joint" type="revolute">
    <origin xyz="-0.0024229 0.032041 -0.001" rpy="0 0 0"/>
    <parent link="R_ring_proximal"/>
    <child link="R_ring_intermediate"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="1.7" effort="1" velocity="0.5"/>
    <mimic joint="R_ring_proximal_joint" multiplier="1" offset="0"/>
  </joint>
  <link name="R_ring_tip">
    <visual>
      <origin xyz="0.00000 0.00000 0.00000" rpy="0 0 0"/>
      <geometry><sphere radius="0.004"/></geometry>
      <material name="tip_ring"/>
    </visual>
  </link>
  <joint name="R_ring_tip_joint" type="fixed">
    <origin xyz="-0.002 0.04 -0.004" rpy="0 0 0"/>
    <parent link="R_ring_intermediate"/>
    <child link="R_ring_tip"/>
  </joint>
  <link name="R_pinky_proximal">
    <visual>
      <origin xyz="-0.00121 0.01602 -0.00500" rpy="0 1.57080 1.64627"/>
      <geometry><cylinder radius="0.0072" length="0.03213"/></geometry>
      <material name="finger"/>
    </visual>
    <visual>
      <origin xyz="0.00000 0.00000 -0.00500" rpy="0 0 0"/>
      <geometry><sphere radius="0.0072"/></geometry>
      <material name="finger"/>
    </visual>
    <collision>
      <origin xyz="-0.00121 0.01602 -0.00500" rpy="0 1.57080 1.64627"/>
      <geometry><cylinder radius="0.0072" length="0.03213"/></geometry>
    </collision>
    <collision>
      <origin xyz="0.00000 0.00000 -0.00500" rpy="0 0 0"/>
      <geometry><sphere radius="0.0072"/></geometry>
    </collision>
  </link>
  <joint name="R_pinky_proximal_joint" type="revolute">
    <origin xyz="0.00028533 -0.13571 0.025488" rpy="3.0369 0 0"/>
    <parent link="R_hand_base_link"/>
    <child link="R_pinky_proximal"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="1.7" effort="1" velocity="0.5"/>
  </joint>
  <link name="R_pinky_intermediate">
    <visual>
      <origin xyz="0.00000 0.00000 -0.00500" rpy="0 0 0"/>
      <geometry><sphere radius="0.00684"/></geometry>
      <material name="finger"/>
    </visual>
    <visual>
      <origin xyz="-0.00085 0.01276 -0.00500" rpy="0 1.57080 1.63731"/>
      <geometry><cylinder radius="0.006624" length="0.02558"/></geometry>
      <material name="finger"/>
    </visual>
    <visual>
      <origin xyz="-0.00170 0.02552 -0.00500" rpy="0 0 0"/>
      <geometry><sphere radius="0.006624"/></geometry>
      <material name="finger"/>
    </visual>
    <collision>
      <origin xyz="0.00000 0.00000 -0.00500" rpy="0 0 0"/>
      <geometry><sphere radius="0.00684"/></geometry>
    </collision>
    <collision>
      <origin xyz="-0.00085 0.01276 -0.00500" rpy="0 1.57080 1.63731"/>
      <geometry><cylinder radius="0.006624" length="0.02558"/></geometry>
    </collision>
    <collision>
      <origin xyz="-0.00170 0.02552 -0.00500" rpy="0 0 0"/>
      <geometry><sphere radius="0.006624"/></geometry>
    </collision>
  </link>
  <joint name="R_pinky_intermediate_joint" type="revolute">
    <origin xyz="-0.0024229 0.032041 -0.001" rpy="0 0 0"/>
    <parent link="R_pinky_proximal"/>
    <child link="R_pinky_intermediate"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="1.7" effort="1" velocity="0.5"/>
    <mimic joint="R_pinky_proximal_joint" multiplier="1" offset="0"/>
  </joint>
  <link name="R_pinky_tip">
    <visual>
      <origin xyz="0.00000 0.00000 0.00000" rpy="0 0 0"/>
      <geometry><sphere radius="0.004"/></geometry>
      <material name="tip_pinky"/>
    </visual>
  </link>
  <joint name="R_pinky_tip_joint" type="fixed">
    <origin xyz="-0.002 0.032 -0.004" rpy="0 0 0"/>
    <parent link="R_pinky_intermediate"/>
    <child link="R_pinky_tip"/>
  </joint>
</robot>
