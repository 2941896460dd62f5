<?xml version="1.0" encoding="UTF-8"?>
<!-- A mobile robot with no hardware: Cruise drives the simulated base forward through
     RobotProcessor's WheelControl service until the base hits the wall 0.6 m ahead; the bumper
     event reaches BumperSensor, which emergency-stops the base. Run:
     opros run profiles/examples/robot/robot.xml --for 5s
     For an iRobot Create 2, set <cris_device> of RobotProcessor to create2:serial:/dev/ttyUSB0@115200. -->
<application_profile>
	<name>robot</name>
	<description>Cruise into a wall; the bumper safety stops the base</description>
	<nodes>
		<node id="base"/>
		<node id="control"/>
	</nodes>
	<subcomponents>
		<subcomponent>
			<node_id>base</node_id>
			<name>RobotProcessor</name>
			<reference>RobotProcessor.xml</reference>
		</subcomponent>
		<subcomponent>
			<node_id>base</node_id>
			<name>BumperSensor</name>
			<reference>BumperSensor.xml</reference>
		</subcomponent>
		<subcomponent>
			<node_id>control</node_id>
			<name>Cruise</name>
			<reference>Cruise.xml</reference>
		</subcomponent>
	</subcomponents>
	<port_connections>
		<port_connection port_type="event">
			<source component_name="RobotProcessor" port_name="bumper"/>
			<target component_name="BumperSensor" port_name="bumper"/>
		</port_connection>
		<port_connection port_type="service">
			<source component_name="BumperSensor" port_name="WheelControl"/>
			<target component_name="RobotProcessor" port_name="WheelControl"/>
		</port_connection>
		<port_connection port_type="service">
			<source component_name="Cruise" port_name="WheelControl"/>
			<target component_name="RobotProcessor" port_name="WheelControl"/>
		</port_connection>
	</port_connections>
</application_profile>
