<?xml version="1.0" encoding="UTF-8"?>
<composite_component_profile>
	<name>Printers</name>
	<description>A MessagePrinter behind the composite's export ports</description>
	<subcomponents>
		<subcomponent>
			<name>Printer</name>
			<reference>MessagePrinter.xml</reference>
		</subcomponent>
	</subcomponents>
	<export_ports>
		<export_port><component_name>Printer</component_name><port_name>DataIn</port_name><port_type>data</port_type><port_dir>input</port_dir><export_port_name>DataIn</export_port_name></export_port>
		<export_port><component_name>Printer</component_name><port_name>EventIn</port_name><port_type>event</port_type><port_dir>input</port_dir><export_port_name>EventIn</export_port_name></export_port>
		<export_port><component_name>Printer</component_name><port_name>MessagePrint</port_name><port_type>service</port_type><port_dir>provided</port_dir><export_port_name>MessagePrint</export_port_name></export_port>
	</export_ports>
	<port_connections/>
</composite_component_profile>
