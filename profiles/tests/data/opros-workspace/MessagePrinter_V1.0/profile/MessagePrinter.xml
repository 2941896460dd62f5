<?xml version="1.0" encoding="UTF-8"?>
<component_profile>
	<name>MessagePrinter</name>
	<description>Prints the messages it receives over its data, event and service ports</description>
	<execution_semantics>
		<type>periodic</type>
		<period>30</period>
		<priority>51</priority>
		<policy>SCHED_FIFO</policy>
		<creation_type>singleton</creation_type>
		<lifecycle_type>start</lifecycle_type>
	</execution_semantics>

	<ports>
		<data_port>
			<name>DataIn</name>
			<data_type>std::string</data_type>
			<usage>input</usage>
			<policy>FIFO</policy>
			<policy_param name="size">10</policy_param>
		</data_port>
		<event_port>
			<name>EventIn</name>
			<data_type>std::string</data_type>
			<usage>input</usage>
		</event_port>
		<service_port>
			<name>MessagePrint</name>
			<type>MessagePrint</type>
			<usage>provided</usage>
			<reference>MessagePrint.xml</reference>
		</service_port>
	</ports>
</component_profile>
