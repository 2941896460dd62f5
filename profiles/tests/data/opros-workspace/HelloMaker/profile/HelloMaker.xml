<?xml version="1.0" encoding="UTF-8"?>
<component_profile>
	<name>HelloMaker</name>
	<description>Makes a message every period and sends it as data, as an event and as a service call</description>
	<execution_semantics>
		<type>periodic</type>
		<period>200</period>
		<priority>50</priority>
		<policy>SCHED_FIFO</policy>
		<creation_type>singleton</creation_type>
		<lifecycle_type>start</lifecycle_type>
	</execution_semantics>

	<properties>
		<property name="message" type="std::string">Hello World</property>
	</properties>

	<ports>
		<data_port>
			<name>DataOut</name>
			<data_type>std::string</data_type>
			<usage>output</usage>
		</data_port>
		<event_port>
			<name>EventOut</name>
			<data_type>std::string</data_type>
			<usage>output</usage>
		</event_port>
		<service_port>
			<name>MessagePrint</name>
			<type>MessagePrint</type>
			<usage>required</usage>
			<reference>MessagePrint.xml</reference>
		</service_port>
	</ports>
</component_profile>
