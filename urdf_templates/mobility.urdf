<?xml version="1.0"?>
<!-- Skeleton of every mobility.urdf that artiaug writes: the writer sets the robot
     name and appends the links and joints. MuJoCo's URDF importer reads only the
     <mujoco> block's compiler, option and size; other simulators ignore it.
     discardvisual="false" keeps the visual meshes, strippath="false" keeps the
     textured_objs/ prefix of mesh paths, balanceinertia and the bounds are a
     safety net under the explicit inertials. -->
<robot name="">
  <mujoco>
    <compiler discardvisual="false" strippath="false" balanceinertia="true" boundmass="1e-6" boundinertia="1e-12"/>
  </mujoco>
</robot>
