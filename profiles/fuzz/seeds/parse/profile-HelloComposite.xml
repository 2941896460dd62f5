<?xml version="1.0" encoding="UTF-8"?>
<application_profile>
	<name>HelloComposite</name>
	<description>The helloworld, the printer a composite</description>
	<subcomponents>
		<subcomponent>
			<node_id>maker</node_id>
			<name>HelloMaker</name>
			<reference>HelloMaker.xml</reference>
		</subcomponent>
		<subcomponent>
			<node_id>printer</node_id>
			<name>Printers</name>
			<reference>Printers.xml</reference>
		</subcomponent>
	</subcomponents>
	<port_connections>
		<port_connection port_type="data">
			<source component_name="HelloMaker" port_name="DataOut"/>
			<target component_name="Printers" port_name="DataIn"/>
		</port_connection>
		<port_connection port_type="event">
			<source component_name="HelloMaker" port_name="EventOut"/>
			<target component_name="Printers" port_name="EventIn"/>
		</port_connection>
		<port_connection port_type="service">
			<source component_name="HelloMaker" port_name="MessagePrint"/>
			<target component_name="Printers" port_name="MessagePrint"/>
		</port_connection>
	</port_connections>
</application_profile>
