<!--
  One robot and one AP in the default arena, for the interactive viewer:
  python -m mujoco.viewer with the option mjcf=models/scene.xml (two dashes before mjcf).
  The scene includes the arena and attaches the robot and AP models (menagerie style: the robot
  file never includes the scene). N-robot worlds are built the same way in Python
  (covcomm/sim/mujoco_world.py): MjSpec attach with the prefix robot{i}/ and ap{k}/.
-->
<mujoco model="diffdrive scene">
  <include file="arena.xml"/>

  <asset>
    <model name="diffdrive" file="diffdrive.xml"/>
    <model name="access_point" file="access_point.xml"/>
  </asset>

  <worldbody>
    <frame name="robot0" pos="1 1 0">
      <attach model="diffdrive" body="chassis" prefix="robot0/"/>
    </frame>
    <frame name="ap0" pos="1.4 1 0">
      <attach model="access_point" body="access_point" prefix="ap0/"/>
    </frame>
  </worldbody>
</mujoco>
