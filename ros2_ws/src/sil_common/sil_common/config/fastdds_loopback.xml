<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of the SIL graph: every socket on the loopback interface, two timing
  settings for a quick start and stop, and two for fewer wake-ups of Fast DDS's threads
  per sample (each commented where it is set).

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
          <!-- at start-up, announce this participant every 250 ms for 10 s (Fast DDS: 5
               times every 100 ms, then every 3 s): the graph's processes start over 1-2 s,
               and those that missed each other's first announcements waited for the next
               3 s one (the simulator waited 3.4-3.8 s for its readers, now 1.5-2.3 s) -->
          <discovery_config>
            <initialAnnouncements>
              <count>40</count>
              <period><sec>0</sec><nanosec>250000000</nanosec></period>
            </initialAnnouncements>
          </discovery_config>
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
    <!-- Reliable writers announce what they hold (a heartbeat) every 100 ms instead of
         Fast DDS's 3 s, so that a node's last samples are acknowledged within that time:
         the flush at exit (sil_common.ros.flush_publishers) waited 2.0 s for the last
         /building/fault_truth and 2.6 s for the last /fdi/diagnosis, topics of 10 Hz and
         less, in a 1 s run (docs/performance.md, "Start and stop") -->
    <!-- ... and they hold back a resend asked for within 20 ms of the sample's sending
         (Fast DDS: 0). A reliable writer starts a timer per reader at every sample it
         sends, to end that hold; at 0 ms the timer fires at once, so its event thread
         woke for every sample (1 100 wake-ups a second for one 1 kHz writer, measured).
         At 20 ms the timer is still running at the next sample and fires once per
         20 ms: 110 wake-ups a second. A lost sample is asked for after the readers'
         20 ms below, when the hold is over, so this does not delay its resend. -->
    <data_writer profile_name="sil_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
        <nackSupressionDuration><sec>0</sec><nanosec>20000000</nanosec></nackSupressionDuration>
      </times>
    </data_writer>
    <!-- Reliable readers answer a writer's heartbeat after 20 ms instead of Fast DDS's 5 ms.
         A writer whose history is full (keep-last 1000: from the second second of a run
         on) sends a heartbeat with every sample, and each reader acknowledges at most
         once per this delay: 200 acknowledgements a second per writer-reader pair at
         5 ms, ten per-sample pairs in the graph, each a wake-up of the reader's event
         thread and of the writer's reception thread. At 20 ms: 50. The price: a lost
         sample is asked for again 15 ms later, and a wait for acknowledgement (replay's
         windows, the flush at exit) lasts up to 15 ms longer (docs/performance.md,
         "Fewer wake-ups of Fast DDS's threads") -->
    <data_reader profile_name="sil_reader" is_default_profile="true">
      <times>
        <heartbeatResponseDelay><sec>0</sec><nanosec>20000000</nanosec></heartbeatResponseDelay>
      </times>
    </data_reader>
  </profiles>
</dds>
