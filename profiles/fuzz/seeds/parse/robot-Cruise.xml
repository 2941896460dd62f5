<?xml version="1.0" encoding="UTF-8"?>
<component_profile>
	<name>Cruise</name>
	<description>Commands a constant twist every period (a stand-in for a planner)</description>
	<execution_semantics>
		<type>periodic</type>
		<period>50</period>
		<priority>50</priority>
		<policy>SCHED_FIFO</policy>
	</execution_semantics>
	<properties>
		<property name="linear" type="double">0.3</property>
		<property name="angular" type="double">0.0</property>
	</properties>
	<data_type_list>
		<reference>RobotTypes.xml</reference>
	</data_type_list>
	<ports>
		<service_port>
			<name>WheelControl</name>
			<type>WheelControl</type>
			<usage>required</usage>
			<reference>WheelControl.xml</reference>
		</service_port>
	</ports>
</component_profile>
