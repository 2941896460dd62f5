<?xml version="1.0" encoding="UTF-8"?>
<!-- The OPRoS helloworld on two nodes: HelloMaker makes a message and sends it to MessagePrinter
     over a data port, an event port and a service port. Run: opros run profiles/examples/hello/hello.xml --for 5s -->
<application_profile>
	<name>hello</name>
	<description>Hello World application on two nodes</description>

	<nodes>
		<node id="maker" restart="on-failure" max_restarts="3" backoff_ms="200"/>
		<node id="printer" restart="on-failure" max_restarts="3" backoff_ms="200"/>
	</nodes>

	<subcomponents>
		<subcomponent>
			<node_id>maker</node_id>
			<name>HelloMaker</name>
			<reference>HelloMaker.xml</reference>
		</subcomponent>
		<subcomponent>
			<node_id>printer</node_id>
			<name>MessagePrinter</name>
			<reference>MessagePrinter.xml</reference>
		</subcomponent>
	</subcomponents>

	<port_connections>
		<port_connection port_type="data">
			<source component_name="HelloMaker" port_name="DataOut"/>
			<target component_name="MessagePrinter" port_name="DataIn"/>
		</port_connection>
		<port_connection port_type="event">
			<source component_name="HelloMaker" port_name="EventOut"/>
			<target component_name="MessagePrinter" port_name="EventIn"/>
		</port_connection>
		<port_connection port_type="service">
			<source component_name="HelloMaker" port_name="MessagePrint"/>
			<target component_name="MessagePrinter" port_name="MessagePrint"/>
		</port_connection>
	</port_connections>
</application_profile>
