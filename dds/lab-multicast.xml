<?xml version="1.0" encoding="UTF-8"?>
<!-- Cyclone DDS for the node's PC in a lab where the robot and the PC share
     one network that carries multicast (docs/quickstart-turtlebot3.md).
     Put the PC's interface on that network in place of wlan0. -->
<CycloneDDS>
  <Domain id="any">
    <General>
      <Interfaces>
        <NetworkInterface name="wlan0" multicast="true"/>
      </Interfaces>
      <AllowMulticast>spdp</AllowMulticast>
    </General>
  </Domain>
</CycloneDDS>
