<?xml version="1.0" encoding="utf-8"?>
<!--
FetchStack2: the Fetch arm of gymnasium-robotics with two 5 cm blocks and two target sites.

The compiler dirs and include files below are relative to gymnasium-robotics' own Fetch asset folder
(gymnasium_robotics/envs/assets/fetch/), whose robot.xml, shared.xml and meshes this model reuses.
torchrl_mega.envs.fetch rewrites them into absolute paths at load time (see `resolve_fetch_model`),
so this file is never loaded as it stands.
-->
<mujoco model="fetch_stack2">
	<compiler angle="radian" coordinate="local" meshdir="../stls/fetch" texturedir="../textures"></compiler>
	<option timestep="0.002">
		<flag warmstart="enable"></flag>
	</option>

	<include file="shared.xml"></include>

	<asset>
		<!-- Distinct colours so renders show which block is meant to go where. -->
		<material name="stack2:block0_mat" specular="0" shininess="0.5" reflectance="0" rgba="0.75 0.2 0.2 1"></material>
		<material name="stack2:block1_mat" specular="0" shininess="0.5" reflectance="0" rgba="0.2 0.3 0.75 1"></material>
	</asset>

	<worldbody>
		<geom name="floor0" pos="0.8 0.75 0" size="0.85 0.7 1" type="plane" condim="3" material="floor_mat"></geom>
		<body name="floor0" pos="0.8 0.75 0">
			<!-- Moved onto the desired goal by the env's render callback; visual only. -->
			<site name="target0" pos="0 0 0.5" size="0.02 0.02 0.02" rgba="0.9 0.2 0.2 0.5" type="sphere"></site>
			<site name="target1" pos="0 0 0.55" size="0.02 0.02 0.02" rgba="0.2 0.3 0.9 0.5" type="sphere"></site>
		</body>

		<include file="robot.xml"></include>

		<body pos="1.3 0.75 0.2" name="table0">
			<geom size="0.25 0.35 0.2" type="box" mass="2000" material="table_mat"></geom>
		</body>

		<!-- Body poses are placeholders: the env sets both free joints on every reset. -->
		<body name="object0" pos="1.3 0.6 0.425">
			<joint name="object0:joint" type="free" damping="0.01"></joint>
			<geom size="0.025 0.025 0.025" type="box" condim="3" name="object0" material="stack2:block0_mat" mass="2"></geom>
			<site name="object0" pos="0 0 0" size="0.02 0.02 0.02" rgba="1 0 0 0" type="sphere"></site>
		</body>

		<body name="object1" pos="1.3 0.9 0.425">
			<joint name="object1:joint" type="free" damping="0.01"></joint>
			<geom size="0.025 0.025 0.025" type="box" condim="3" name="object1" material="stack2:block1_mat" mass="2"></geom>
			<site name="object1" pos="0 0 0" size="0.02 0.02 0.02" rgba="0 0 1 0" type="sphere"></site>
		</body>

		<light directional="true" ambient="0.2 0.2 0.2" diffuse="0.8 0.8 0.8" specular="0.3 0.3 0.3" castshadow="false" pos="0 0 4" dir="0 0 -1" name="light0"></light>
	</worldbody>

	<actuator>
		<position ctrllimited="true" ctrlrange="0 0.2" joint="robot0:l_gripper_finger_joint" kp="30000" name="robot0:l_gripper_finger_joint" user="1"></position>
		<position ctrllimited="true" ctrlrange="0 0.2" joint="robot0:r_gripper_finger_joint" kp="30000" name="robot0:r_gripper_finger_joint" user="1"></position>
	</actuator>
</mujoco>
