"""The robots shipped with iac-gym: URDF files (inertial and kinematic data only) with their
licences, and the kinematic trees extracted from them (JSON, read without Pinocchio).

``panda.urdf``: Franka Emika Panda, from example-robot-data 6.0.0 (upstream
frankaemika/franka_ros, franka_description; Apache-2.0, ``LICENSE-panda``). ``ur5.urdf``:
Universal Robots UR5, from example-robot-data 6.0.0 (upstream ros-industrial/universal_robot,
ur_description; BSD, ``LICENSE-ur5``). Both stripped of their visual, collision, Gazebo and
transmission elements (``python -m iac_gym.systems.robots --strip SOURCE NAME``).

``python -m iac_gym.systems.robots`` (needs Pinocchio) extracts ``panda.json`` and ``ur5.json``
from the URDFs again (``iac_gym.systems.rigid_body.write_shipped_trees``); a test checks that
the shipped JSON is what the shipped URDF gives.
"""
