<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS defaults for every dkmpc process (FASTRTPS_DEFAULT_PROFILES_FILE, set by ./dkmpc and
     the test harness).  Only the writers' heartbeat: a reliable reader learns of a lost sample and
     asks for it again on the writer's heartbeat.  Fast DDS's default period, 3 s, let a lost sample
     hold a reliable stream back for up to 2.9 s under 2 % loss; 50 ms bounds that to about a control
     period.  QoS (reliability, depth, durability) stays the nodes' choice (dkmpc_ros/qos.py). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="dkmpc_default_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>50000000</nanosec>
      </heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
