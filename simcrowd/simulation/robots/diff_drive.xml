<!--
  Differential-drive indoor robot (Kobuki-like layout, scaled up): a 0.30 m radius base on two
  driven wheels with a frictionless caster fore and aft. The numbers here must agree with
  DIFF_DRIVE in diff_drive.py; scene_spec() checks them and refuses a mismatch.

  Frame: the "robot" body origin is on the ground under the midpoint of the wheel axle, +x forward,
  +z up, so the free joint's linear velocity is the unicycle's v directly.

  Collision bits (contype, conaffinity), kept in diff_drive.py as module constants:
    floor / static world  (1, 0)
    robot base            (0, 1)  hits only the floor / static world
    wheels, casters       (0, 1)  hit only the floor / static world
    pedestrians (world)   (0, 0)  hit nothing: visible bodies only

  Pedestrians take no part in MuJoCo contacts. They are mocap bodies (infinite mass), so any
  contact stiff enough to keep them out of the robot throws the robot at the walker's speed
  (a zero-command robot was pushed 12 m, and up to 8.6 m/s). A contact soft enough to keep a
  standing robot under 0.3 m (time constant 1 s or more) lets a walker 0.55 m into it, so it keeps
  nobody out, and still slides the robot away from anyone who stays in it. Collisions are
  measured geometrically by the metrics instead; see robots/README.md for the figures.
-->
<mujoco model="diff_drive">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="wheel">
      <!-- The wheel collides as a sphere of the wheel radius: one contact point under the hub.
           A cylinder gives two rim contacts whose scrub while turning rocks the chassis and costs
           about 2-4% of the turn rate; the sphere tracks within 0.5%. Rubber friction comes from
           the floor (scene_spec). -->
      <geom type="sphere" size="0.08" contype="0" conaffinity="1" condim="3" mass="0.6" group="3"
            rgba="0.1 0.1 0.1 0.3"/>
      <!-- Armature stands in for the gearbox's reflected inertia. No joint damping: it would show
           up as a steady tracking error of damping/kv. -->
      <joint type="hinge" axis="0 1 0" armature="0.02"/>
      <default class="wheel_visual">
        <geom type="cylinder" size="0.08 0.02" zaxis="0 1 0" contype="0" conaffinity="0" mass="0"
              group="1" rgba="0.1 0.1 0.1 1"/>
      </default>
    </default>
    <default class="caster">
      <!-- priority 1 makes this geom's condim=1 (frictionless normal contact) win over the floor's 3. -->
      <geom type="sphere" size="0.03" contype="0" conaffinity="1" condim="1" priority="1"
            mass="0.1" rgba="0.6 0.6 0.6 1"/>
    </default>
    <!-- kv [N m s/rad]: a ~10 ms time constant against the robot's reflected inertia. The torque
         limit [N m] is about 3x what the 1 m/s^2 acceleration limit needs and below the wheel's
         friction limit (about 2.9 N m with half the weight on the wheels), so a saturated motor
         does not spin its wheel. -->
    <default class="wheel_motor">
      <velocity kv="4" ctrlrange="-15 15" forcerange="-2 2"/>
    </default>
  </default>

  <worldbody>
    <body name="robot">
      <freejoint name="robot_root"/>
      <!-- Chassis and payload as one cylinder, 0.04 m ground clearance, 0.36 m top. -->
      <geom name="robot_base" type="cylinder" size="0.30 0.16" pos="0 0 0.20" mass="13.6"
            contype="0" conaffinity="1" rgba="0.2 0.4 0.8 1"/>
      <!-- Heading marker, visual only. -->
      <geom name="robot_nose" type="box" size="0.05 0.02 0.005" pos="0.25 0 0.365" contype="0"
            conaffinity="0" mass="0" rgba="1 1 1 1"/>
      <geom name="caster_front" class="caster" pos="0.22 0 0.03"/>
      <geom name="caster_rear" class="caster" pos="-0.22 0 0.03"/>
      <body name="left_wheel" pos="0 0.22 0.08">
        <joint name="left_wheel_hinge" class="wheel"/>
        <geom name="left_wheel_geom" class="wheel"/>
        <geom name="left_wheel_visual" class="wheel_visual"/>
      </body>
      <body name="right_wheel" pos="0 -0.22 0.08">
        <joint name="right_wheel_hinge" class="wheel"/>
        <geom name="right_wheel_geom" class="wheel"/>
        <geom name="right_wheel_visual" class="wheel_visual"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- ctrl = wheel angular speed [rad/s], positive drives the robot forward. -->
    <velocity name="left_wheel" class="wheel_motor" joint="left_wheel_hinge"/>
    <velocity name="right_wheel" class="wheel_motor" joint="right_wheel_hinge"/>
  </actuator>
</mujoco>
