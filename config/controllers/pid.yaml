# PID alone: the DOB observes but does not compensate.
/**/controller:
  ros__parameters:
    dob.enabled: false
