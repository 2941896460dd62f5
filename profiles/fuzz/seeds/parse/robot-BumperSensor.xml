<?xml version="1.0" encoding="UTF-8"?>
<component_profile>
	<name>BumperSensor</name>
	<description>Emergency-stops the base when a bumper is pressed</description>
	<execution_semantics>
		<type>periodic</type>
		<period>10</period>
		<priority>70</priority>
		<policy>SCHED_FIFO</policy>
	</execution_semantics>
	<data_type_list>
		<reference>RobotTypes.xml</reference>
	</data_type_list>
	<ports>
		<event_port>
			<name>bumper</name>
			<data_type>BumperEvent</data_type>
			<usage>input</usage>
		</event_port>
		<service_port>
			<name>WheelControl</name>
			<type>WheelControl</type>
			<usage>required</usage>
			<reference>WheelControl.xml</reference>
		</service_port>
	</ports>
</component_profile>
