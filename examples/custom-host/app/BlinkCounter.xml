<?xml version="1.0" encoding="UTF-8"?>
<component_profile>
	<name>BlinkCounter</name>
	<description>Counts the LED's rising edges</description>
	<execution_semantics>
		<type>periodic</type>
		<period>10</period>
		<priority>40</priority>
	</execution_semantics>
	<ports>
		<data_port>
			<name>led</name>
			<data_type>unsigned char</data_type>
			<usage>input</usage>
			<policy>FIFO</policy>
			<policy_param name="size">8</policy_param>
		</data_port>
	</ports>
</component_profile>
