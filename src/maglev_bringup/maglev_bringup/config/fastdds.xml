<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS defaults for the maglev graph (the launcher and the launch file point FASTRTPS_DEFAULT_PROFILES_FILE
  here unless the user set a profiles file of their own).

  A reliable reader delivers samples in order: after a sample was lost (the reader's process stalled and its
  shared-memory port overflowed, say), every later sample waits until the writer repairs the lost one, which it
  does once the reader answers a heartbeat. Fast DDS sends one every 3 s by default, longer than the lockstep
  plate waits before it trips the current driver (10 x lockstep_timeout: 2 s at 0.2 s), so a node that
  resumed after a stall could stay silent through the whole re-arm. A heartbeat every 50 ms repairs a loss
  within about that. (The launcher also sets FASTDDS_BUILTIN_TRANSPORTS=UDPv4: see transport_env.)
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <data_writer profile_name="maglev_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod>
          <sec>0</sec>
          <nanosec>50000000</nanosec>
        </heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
