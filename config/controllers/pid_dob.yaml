# PID with the disturbance observer compensating.
/**/controller:
  ros__parameters:
    dob.enabled: true
