<?xml version="1.0" encoding="UTF-8"?>
<!-- Payload structs of the robot components (their Rust types are registered by the components crate). -->
<data_type>
	<struct name="TwistCmd">
		<item type="double">linear</item>
		<item type="double">angular</item>
	</struct>
	<struct name="OdometryMsg">
		<item type="double">x</item>
		<item type="double">y</item>
		<item type="double">theta</item>
		<item type="double">linear</item>
		<item type="double">angular</item>
		<item type="unsigned long">stamp_ns</item>
	</struct>
	<struct name="SensorMsg">
		<item type="double">voltage</item>
		<item type="double">current</item>
		<item type="double">charge</item>
		<item type="double">capacity</item>
		<item type="unsigned long">stamp_ns</item>
	</struct>
	<struct name="BumperEvent">
		<item type="unsigned long">stamp_ns</item>
	</struct>
</data_type>
