# Fig. 4: unit step set-point, input disturbance step of 0.5 at 4 s, 8 s.
/**/plant:
  ros__parameters:
    duration: 8.0
/**/reference:
  ros__parameters:
    profile: step
    amplitude: 1.0
    start_time: 0.0
/**/disturbance:
  ros__parameters:
    profile: step
    amplitude: 0.5
    start_time: 4.0
