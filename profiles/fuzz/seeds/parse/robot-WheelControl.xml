<?xml version="1.0" encoding="UTF-8"?>
<service_port_type_profile>
<service_port_type>
	<type_name>WheelControl</type_name>
	<method name="set_twist" return_type="int" call_type="blocking">
		<param index="1">
			<type>TwistCmd</type>
			<name>command</name>
		</param>
	</method>
	<method name="stop" return_type="void" call_type="blocking"/>
	<method name="emergency_stop" return_type="void" call_type="nonblocking"/>
	<method name="release" return_type="void" call_type="nonblocking"/>
	<method name="get_odometry" return_type="OdometryMsg" call_type="blocking"/>
</service_port_type>
</service_port_type_profile>
