# Figs. 5-6: zero set-point, sinusoidal input disturbance of amplitude 3 at 1 Hz, 8 s.
/**/plant:
  ros__parameters:
    duration: 8.0
/**/reference:
  ros__parameters:
    profile: none
/**/disturbance:
  ros__parameters:
    profile: sine
    amplitude: 3.0
    frequency_hz: 1.0
