<?xml version="1.0" encoding="UTF-8"?>
<component_profile>
	<name>Blinker</name>
	<description>Toggles an LED every period</description>
	<execution_semantics>
		<type>periodic</type>
		<period>20</period>
		<priority>40</priority>
	</execution_semantics>
	<ports>
		<data_port>
			<name>led</name>
			<data_type>unsigned char</data_type>
			<usage>output</usage>
		</data_port>
	</ports>
</component_profile>
