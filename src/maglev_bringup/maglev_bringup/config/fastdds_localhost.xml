<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profiles for the maglev graph on this machine only: what the launcher gives the nodes for
  ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (its default) unless the user named a profiles file of their own.

  rmw_fastrtps realises LOCALHOST with transports of its own, a shared-memory one and a UDP one, and no
  FASTDDS_BUILTIN_TRANSPORTS setting removes the shared memory. Fast DDS 2.14's shared-memory transport declares
  the port of a process that stops reading (a stall, a debugger, SIGSTOP) a zombie, and the process, once it runs
  again, listens where nobody writes: deaf until its peers restart (measured in the recovery soak, 2026-12-19:
  docs/reliability.md). So the launcher sets ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT for the nodes, with which
  rmw leaves the participant to this profile, and this profile does what LOCALHOST means, over UDP only: every
  socket on 127.0.0.1, no multicast, discovery by unicast to the participants on 127.0.0.1 (32 of them, as rmw's
  LOCALHOST). Processes with rmw's own LOCALHOST (shared memory and UDP) still talk to these nodes over UDP.

  The writer profile is config/fastdds.xml's (the profiles for the other discovery ranges): a heartbeat every
  50 ms repairs a sample lost while a reader stalled within about that, not Fast DDS's default 3 s.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>maglev_udp_localhost</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
        <maxInitialPeersRange>32</maxInitialPeersRange>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="maglev_localhost" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>maglev_udp_localhost</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <!-- a unicast locator of its own: no default multicast locator -->
          <metatrafficUnicastLocatorList>
            <locator/>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator>
              <udpv4>
                <address>127.0.0.1</address>
              </udpv4>
            </locator>
          </initialPeersList>
        </builtin>
      </rtps>
    </participant>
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
