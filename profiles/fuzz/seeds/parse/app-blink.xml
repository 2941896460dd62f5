<?xml version="1.0" encoding="UTF-8"?>
<application_profile>
	<name>blink</name>
	<description>A user's own components in a user's own host binary</description>
	<subcomponents>
		<subcomponent>
			<node_id>led</node_id>
			<name>Blinker</name>
			<reference>Blinker.xml</reference>
		</subcomponent>
		<subcomponent>
			<node_id>monitor</node_id>
			<name>BlinkCounter</name>
			<reference>BlinkCounter.xml</reference>
		</subcomponent>
	</subcomponents>
	<port_connections>
		<port_connection port_type="data">
			<source component_name="Blinker" port_name="led"/>
			<target component_name="BlinkCounter" port_name="led"/>
		</port_connection>
	</port_connections>
</application_profile>
