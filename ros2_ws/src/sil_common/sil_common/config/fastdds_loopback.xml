<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of the SIL graph: every socket on the loopback interface.

  Loaded by scripts/env.sh (FASTRTPS_DEFAULT_PROFILES_FILE, the name Fast DDS 2.14 of the
  Jazzy wheels reads; FASTDDS_DEFAULT_PROFILES_FILE for Fast DDS 3). Opt out for a real
  deployment across machines: `SIL_DDS_LOOPBACK=0 source scripts/env.sh` (docs/reliability.md).

  Transports: shared memory, and UDPv4 restricted to 127.0.0.1 (interfaceWhiteList: the
  syntax Fast DDS 2.14 takes; it also takes <interfaces><allowlist>, measured identical).
  No built-in transports. Discovery as ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST does it
  (unicast to 127.0.0.1, no multicast), written here because rmw_fastrtps of Jazzy adds an
  unrestricted UDPv4 transport of its own in LOCALHOST mode: with LOCALHOST set, two output
  sockets per process were bound to 0.0.0.0 and to the Ethernet address although this
  profile was loaded. So env.sh sets the range to SYSTEM_DEFAULT, which leaves Fast DDS
  to this profile.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>sil_shm</transport_id>
        <type>SHM</type>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>sil_udp_loopback</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
        <!-- participants per host and domain that unicast discovery finds (rmw's LOCALHOST
             mode uses 32 too; the graph has at most 13 processes) -->
        <maxInitialPeersRange>32</maxInitialPeersRange>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="sil_loopback" is_default_profile="true">
      <rtps>
        <builtin>
          <metatrafficUnicastLocatorList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </initialPeersList>
        </builtin>
        <!-- no defaultUnicastLocatorList: each transport then listens on its own default
             locators (shared memory, and UDP on the allowed interface only), so user data
             still goes through shared memory -->
        <userTransports>
          <transport_id>sil_shm</transport_id>
          <transport_id>sil_udp_loopback</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
