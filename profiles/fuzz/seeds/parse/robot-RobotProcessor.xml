<?xml version="1.0" encoding="UTF-8"?>
<component_profile>
	<name>RobotProcessor</name>
	<description>Drives a mobile base through CRIS: WheelControl service, odometry and sensor data, bumper events</description>
	<cris_device>sim</cris_device>
	<execution_semantics>
		<type>periodic</type>
		<period>10</period>
		<priority>60</priority>
		<policy>SCHED_FIFO</policy>
	</execution_semantics>
	<properties>
		<!-- A wall 0.6 m ahead of the simulated base. -->
		<property name="world" type="string">rect:0.6,-1,0.7,1</property>
		<property name="deadman_ms" type="int">500</property>
	</properties>
	<data_type_list>
		<reference>RobotTypes.xml</reference>
	</data_type_list>
	<ports>
		<data_port>
			<name>odometry</name>
			<data_type>OdometryMsg</data_type>
			<usage>output</usage>
		</data_port>
		<data_port>
			<name>sensors</name>
			<data_type>SensorMsg</data_type>
			<usage>output</usage>
		</data_port>
		<event_port>
			<name>bumper</name>
			<data_type>BumperEvent</data_type>
			<usage>output</usage>
		</event_port>
		<service_port>
			<name>WheelControl</name>
			<type>WheelControl</type>
			<usage>provided</usage>
			<reference>WheelControl.xml</reference>
		</service_port>
	</ports>
</component_profile>
