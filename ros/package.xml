<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sssmnet</name>
  <version>0.1.0</version>
  <description>Stereo depth node that keeps learning (SsSMnet): stereo_msgs/DisparityImage, REP-118 depth, confidence and an organised XYZRGB point cloud from rectified stereo images, with self-supervised online adaptation.</description>
  <maintainer email="sssmnet@example.com">sssmnet maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ros2launch</exec_depend>

  <export>
    <build_type>ament_cargo</build_type>
  </export>
</package>
