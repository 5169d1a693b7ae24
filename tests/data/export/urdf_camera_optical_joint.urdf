<?xml version="1.0"?>
<robot name="camera0">
  <link name="camera0/camera_link"/>
  <link name="camera0/camera_optical_link"/>
  <joint name="camera0/camera_optical_link_joint" type="fixed">
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 -1.5707963267948966"/>
    <parent link="camera0/camera_link"/>
    <child link="camera0/camera_optical_link"/>
  </joint>
</robot>
