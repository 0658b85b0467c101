# Fig. 7: track a 1 Hz sine of amplitude 1 against a sine disturbance of
# amplitude 5 at 2*pi Hz (the paper's wording), 8 s.
/**/plant:
  ros__parameters:
    duration: 8.0
/**/reference:
  ros__parameters:
    profile: sine
    amplitude: 1.0
    frequency_hz: 1.0
/**/disturbance:
  ros__parameters:
    profile: sine
    amplitude: 5.0
    frequency_hz: 6.283185307179586
