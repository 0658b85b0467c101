<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of the dob_servo scripts and tests (FASTRTPS_DEFAULT_PROFILES_FILE,
  set by scripts/run_experiment.sh and scripts/test.sh unless the caller set it).
  Only discovery changes: a new participant announces itself 20 times at 50 ms
  instead of 5 times at 100 ms. Nodes started together miss some of one another's
  first announcements; with the default the next one came 3 s later (the
  announcement period), so the plant matched its peers 2.7 s after the last one
  started. With this profile: within 0.1 s.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="dob_servo_participant" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <initialAnnouncements>
            <count>20</count>
            <period><nanosec>50000000</nanosec></period>
          </initialAnnouncements>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
