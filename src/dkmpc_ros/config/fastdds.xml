<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS defaults for every dkmpc process (FASTRTPS_DEFAULT_PROFILES_FILE, set by ./dkmpc and
     the test harness).  QoS (reliability, depth, durability) stays the nodes' choice (dkmpc_ros/qos.py).
     The participants' announcement period: a participant that starts (a node, every `ros2` command)
     often does not hear the others' answer to its first announcement and learns of each only at its
     next periodic one; Fast DDS's default period, 3 s, made `ros2 node list` wait up to 3 s for
     nodes that were running all along.  0.5 s bounds that wait (./dkmpc bench discovery, 5 idle
     nodes, 20 fresh participants, two runs on a loaded 2-core machine: all seen after median
     0.32-0.51 s, max 0.49-0.87 s, against 1.95-2.29 s and 2.49-3.66 s with the 3 s period), for
     0.15 % of a core per idle node instead of 0.04 %; the lease (how long a silent participant
     counts as alive) stays Fast DDS's 20 s. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="dkmpc_default_participant" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseAnnouncement>
            <sec>0</sec>
            <nanosec>500000000</nanosec>
          </leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
  <!-- The writers' heartbeat: a reliable reader learns of a lost sample and asks for it again on the
       writer's heartbeat.  Fast DDS's default period, 3 s, let a lost sample hold a reliable stream
       back for up to 2.9 s under 2 % loss; 50 ms bounds that to about a control period. -->
  <data_writer profile_name="dkmpc_default_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>50000000</nanosec>
      </heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
