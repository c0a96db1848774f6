<!-- One scene description for both worlds (docs/design.md §2-§3): the PR2 left arm and gripper built from
     primitives, a table, the overhead camera, the task object ("Pikachu"), the throwing ball and a
     pool of visual-only distractors. The `robot` world perturbs the compiled model in Python
     (dppt/sim/worlds.py); nothing here differs between worlds.

     Collision bits: static world contype=1; arm contype=2 (no self-collision); ball contype=4
     (never touches the arm, it is held by the weld `ball_in_hand` until release);
     distractors contype=0 (visual only: they test perception, not physics). -->
<mujoco model="pr2_left_arm_scene">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" integrator="implicitfast" cone="elliptic" impratio="5"/>
  <visual>
    <global offwidth="640" offheight="480"/>
    <quality shadowsize="0" offsamples="0"/>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
  </visual>

  <default>
    <geom contype="1" conaffinity="1" friction="1 0.005 0.0001" solref="0.005 1"/>
    <default class="arm">
      <!-- links above the wrist collide with nothing (only the hand touches the table and the
           object); this keeps the commanded and executed paths close, see arm.safety_layer -->
      <geom contype="2" conaffinity="0" rgba="0.75 0.75 0.78 1"/>
      <!-- margin: the limit constraint engages 0.06 rad early, so joints never pass their range
           (tests/test_arm.py, over 1000 random and saturated trajectories) -->
      <joint damping="1.0" armature="0.05" solreflimit="0.004 1" margin="0.06"/>
    </default>
    <default class="finger">
      <geom contype="2" conaffinity="1" type="box" condim="4" friction="1.5 0.02 0.0002"
            solimp="0.95 0.99 0.001" solref="0.004 1" rgba="0.2 0.2 0.2 1"/>
    </default>
    <default class="distractor">
      <geom contype="0" conaffinity="0" group="1"/>
    </default>
  </default>

  <asset>
    <texture name="floor" type="2d" builtin="checker" rgb1="0.32 0.33 0.35" rgb2="0.28 0.29 0.31"
             width="64" height="64"/>
    <material name="floor" texture="floor" texrepeat="6 6"/>
    <material name="table" rgba="0.62 0.52 0.40 1"/>
    <material name="pikachu" rgba="0.98 0.85 0.10 1"/>
    <material name="pikachu_dark" rgba="0.15 0.12 0.05 1"/>
  </asset>

  <worldbody>
    <light name="top" pos="0.6 0.2 2.5" dir="0 0 -1" diffuse="0.55 0.55 0.55" castshadow="false"/>
    <geom name="floor" type="plane" size="3 3 0.05" material="floor"/>
    <!-- Table: top surface at z = 0.4 m, in front of the robot. -->
    <geom name="table" type="box" pos="1.05 0.15 0.375" size="0.75 0.75 0.025" material="table"/>
    <!-- The overhead camera above the robot's head, looking down at the table (pose set by
         dppt/sim/camera.py through a look-at; the robot world perturbs it). It renders the
         central 550x350 crop of a 50-degree 640x480 frame directly, so its fovy is the crop's:
         2 atan(350/480 tan 25 deg) (dppt.sim.camera.crop_fovy). -->
    <camera name="overhead" pos="-0.05 0.15 1.75" xyaxes="0 -1 0 0.8269 0 0.5623" fovy="37.5577099915"/>
    <!-- A side view for figures and the README only (never an observation). -->
    <camera name="side" pos="1.5 -1.0 1.35" xyaxes="0.8321 0.5547 0 -0.2937 0.4405 0.8484" fovy="50"/>

    <!-- PR2 base and torso (static, visual only). -->
    <geom name="base" type="box" pos="-0.1 0 0.15" size="0.32 0.32 0.15" rgba="0.3 0.3 0.32 1"
          contype="0" conaffinity="0"/>
    <geom name="torso" type="box" pos="-0.15 0 0.6" size="0.12 0.14 0.3" rgba="0.35 0.35 0.38 1"
          contype="0" conaffinity="0"/>

    <!-- PR2 left arm (pr2_description, reflect=+1): torso_lift_link 0.74 m above the base. -->
    <body name="torso_lift_link" pos="-0.05 0 0.74" childclass="arm">
      <body name="l_shoulder_pan_link" pos="0 0.188 0" gravcomp="1">
        <joint name="l_shoulder_pan_joint" axis="0 0 1" range="-0.7146 2.2854" armature="0.3"/>
        <inertial pos="-0.001 0.0 -0.1" mass="25.8" diaginertia="0.87 0.87 0.28"/>
        <geom name="shoulder_pan" type="cylinder" pos="0 0 -0.1" size="0.1 0.12"/>
        <body name="l_shoulder_lift_link" pos="0.1 0 0" gravcomp="1">
          <joint name="l_shoulder_lift_joint" axis="0 1 0" range="-0.5236 1.3963" armature="0.3"/>
          <inertial pos="0.02 0 0" mass="2.75" diaginertia="0.02 0.02 0.015"/>
          <geom name="shoulder_lift" type="sphere" size="0.09"/>
          <body name="l_upper_arm_roll_link" pos="0 0 0" gravcomp="1">
            <joint name="l_upper_arm_roll_joint" axis="1 0 0" range="-0.8 3.9" armature="0.1"/>
            <inertial pos="0.21 0 0" mass="6.02" diaginertia="0.015 0.09 0.09"/>
            <geom name="upper_arm" type="capsule" fromto="0.05 0 0 0.36 0 0" size="0.065"/>
            <body name="l_elbow_flex_link" pos="0.4 0 0" gravcomp="1">
              <joint name="l_elbow_flex_joint" axis="0 1 0" range="-2.3213 0" armature="0.1"/>
              <inertial pos="0 0 0" mass="1.90" diaginertia="0.004 0.004 0.003"/>
              <geom name="elbow" type="sphere" size="0.06"/>
              <body name="l_forearm_roll_link" pos="0 0 0" gravcomp="1">
                <joint name="l_forearm_roll_joint" axis="1 0 0" armature="0.05"/>
                <inertial pos="0.18 0 0" mass="2.58" diaginertia="0.004 0.02 0.02"/>
                <geom name="forearm" type="capsule" fromto="0.06 0 0 0.28 0 0" size="0.05"/>
                <body name="l_wrist_flex_link" pos="0.321 0 0" gravcomp="1">
                  <joint name="l_wrist_flex_joint" axis="0 1 0" range="-2.18 0" armature="0.02"/>
                  <inertial pos="0 0 0" mass="0.61" diaginertia="0.0007 0.0007 0.0007"/>
                  <geom name="wrist" type="sphere" size="0.035"/>
                  <body name="l_gripper_palm_link" pos="0 0 0" gravcomp="1">
                    <joint name="l_wrist_roll_joint" axis="1 0 0" armature="0.02"/>
                    <inertial pos="0.06 0 0" mass="0.58" diaginertia="0.0004 0.0008 0.0008"/>
                    <geom name="palm" type="box" pos="0.07 0 0" size="0.055 0.055 0.03" conaffinity="1"/>
                    <!-- Tool frame: 0.18 m beyond the wrist-roll axis, between the fingertips. -->
                    <site name="tool" pos="0.18 0 0" size="0.008" rgba="1 0 0 0.6" group="2"/>
                    <body name="l_finger_l" pos="0.13 0.045 0" gravcomp="1">
                      <joint name="l_finger_l_joint" type="slide" axis="0 1 0" range="-0.045 0" margin="0"
                             damping="2" armature="0.01"/>
                      <inertial pos="0.02 0 0" mass="0.05" diaginertia="1e-5 1e-5 1e-5"/>
                      <geom name="finger_l" class="finger" pos="0.03 0.006 0"
                            size="0.03 0.006 0.012"/>
                    </body>
                    <body name="l_finger_r" pos="0.13 -0.045 0" gravcomp="1">
                      <joint name="l_finger_r_joint" type="slide" axis="0 -1 0" range="-0.045 0" margin="0"
                             damping="2" armature="0.01"/>
                      <inertial pos="0.02 0 0" mass="0.05" diaginertia="1e-5 1e-5 1e-5"/>
                      <geom name="finger_r" class="finger" pos="0.03 -0.006 0"
                            size="0.03 0.006 0.012"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>

    <!-- The task object: a small toy-like compound of yellow primitives ("Pikachu"). Its origin
         is at its base centre; it stands 0.10 m tall and is 0.045 m wide at the body. -->
    <body name="object" pos="0.6 0.2 0.5">
      <freejoint name="object_free"/>
      <inertial pos="0 0 0.04" mass="0.08" diaginertia="6e-5 6e-5 4e-5"/>
      <geom name="object_body" type="box" pos="0 0 0.03" size="0.02 0.0225 0.03"
            material="pikachu" friction="1.5 0.02 0.0002" condim="4"/>
      <geom name="object_head" type="sphere" pos="0 0 0.075" size="0.02" material="pikachu"
            friction="1.5 0.02 0.0002" condim="4"/>
      <geom name="object_ear_l" type="capsule" fromto="0 0.012 0.088 0 0.024 0.11" size="0.005"
            material="pikachu_dark" contype="0" conaffinity="0"/>
      <geom name="object_ear_r" type="capsule" fromto="0 -0.012 0.088 0 -0.024 0.11" size="0.005"
            material="pikachu_dark" contype="0" conaffinity="0"/>
    </body>

    <!-- The throwing ball; held by the weld `ball_in_hand` until the release step. -->
    <body name="ball" pos="0 -0.6 0.04">
      <freejoint name="ball_free"/>
      <geom name="ball" type="sphere" size="0.025" mass="0.05" rgba="0.9 0.1 0.1 1" contype="4"
            conaffinity="1" friction="0.8 0.005 0.0001"/>
    </body>

    <!-- The reach target marker (visual only; parked when unused). -->
    <body name="target" mocap="true" pos="0 0 -1">
      <geom type="cylinder" size="0.02 0.001" rgba="1 0.1 0.1 1" contype="0" conaffinity="0"/>
    </body>

    <!-- Distractor pool, visual only, placed by mocap (parked below the floor when unused).
         known: seen by perception training; unknown: never seen (docs/design.md §3). -->
    <body name="known_0" mocap="true" pos="0 0 -1" childclass="distractor">
      <geom type="box" size="0.025 0.025 0.025" pos="0 0 0.025" rgba="0.85 0.1 0.1 1"/>
    </body>
    <body name="known_1" mocap="true" pos="0 0 -1" childclass="distractor">
      <geom type="cylinder" size="0.025 0.03" pos="0 0 0.03" rgba="0.1 0.3 0.9 1"/>
    </body>
    <body name="known_2" mocap="true" pos="0 0 -1" childclass="distractor">
      <geom type="sphere" size="0.03" pos="0 0 0.03" rgba="0.1 0.7 0.2 1"/>
    </body>
    <body name="known_3" mocap="true" pos="0 0 -1" childclass="distractor">
      <geom type="box" size="0.04 0.015 0.02" pos="0 0 0.02" rgba="0.95 0.95 0.95 1"/>
    </body>
    <body name="unknown_0" mocap="true" pos="0 0 -1" childclass="distractor">
      <geom type="capsule" size="0.018 0.035" pos="0 0 0.018" euler="0 1.5708 0"
            rgba="0.6 0.2 0.8 1"/>
    </body>
    <body name="unknown_1" mocap="true" pos="0 0 -1" childclass="distractor">
      <geom type="ellipsoid" size="0.035 0.025 0.02" pos="0 0 0.02" rgba="1.0 0.5 0.05 1"/>
    </body>
    <body name="unknown_2" mocap="true" pos="0 0 -1" childclass="distractor">
      <geom type="cylinder" size="0.02 0.045" pos="0 0 0.045" rgba="0.95 0.75 0.2 1"/>
      <geom type="sphere" size="0.022" pos="0 0 0.095" rgba="0.95 0.75 0.2 1"/>
    </body>
    <body name="unknown_3" mocap="true" pos="0 0 -1" childclass="distractor">
      <geom type="box" size="0.03 0.03 0.01" pos="0 0 0.01" rgba="0.1 0.8 0.8 1"/>
      <geom type="box" size="0.012 0.012 0.03" pos="0 0 0.04" rgba="0.1 0.1 0.1 1"/>
    </body>
  </worldbody>

  <equality>
    <!-- The two fingers move symmetrically (one gripper command). -->
    <joint name="finger_coupling" joint1="l_finger_r_joint" joint2="l_finger_l_joint"/>
    <!-- Ball held in the hand at the tool frame until the release step (throw task). -->
    <weld name="ball_in_hand" body1="ball" body2="l_gripper_palm_link" relpose="-0.16 0 0 1 0 0 0"
          active="false" solref="0.005 1"/>
  </equality>

  <sensor>
    <!-- Recorded at every physics step by mujoco.rollout: what the rewards are computed from. -->
    <framepos name="tool_pos" objtype="site" objname="tool"/>
    <framepos name="object_pos" objtype="xbody" objname="object"/>
    <framepos name="ball_pos" objtype="xbody" objname="ball"/>
  </sensor>

  <actuator>
    <!-- Joint-velocity servos (docs/design.md §3): ctrl in rad/s, force limited to the PR2's efforts. -->
    <velocity name="v_shoulder_pan" joint="l_shoulder_pan_joint" kv="150" forcerange="-30 30"/>
    <velocity name="v_shoulder_lift" joint="l_shoulder_lift_joint" kv="150" forcerange="-30 30"/>
    <velocity name="v_upper_arm_roll" joint="l_upper_arm_roll_joint" kv="60" forcerange="-30 30"/>
    <velocity name="v_elbow_flex" joint="l_elbow_flex_joint" kv="60" forcerange="-30 30"/>
    <velocity name="v_forearm_roll" joint="l_forearm_roll_joint" kv="20" forcerange="-30 30"/>
    <velocity name="v_wrist_flex" joint="l_wrist_flex_joint" kv="15" forcerange="-10 10"/>
    <velocity name="v_wrist_roll" joint="l_wrist_roll_joint" kv="10" forcerange="-10 10"/>
    <!-- Gripper: finger opening per side, 0 (closed) to 0.045 m (open), 0.09 m in all. -->
    <position name="gripper" joint="l_finger_l_joint" kp="300" ctrlrange="-0.045 0"
              forcerange="-40 40"/>
  </actuator>
</mujoco>
