<?xml version='1.0' encoding='UTF-8'?>
<root>
 <tabbed_widget name="Main Window" parent="main_window">
  <Tab tab_name="servo" containers="1">
   <Container>
    <DockSplitter orientation="-" count="4" sizes="0.250000;0.250000;0.250000;0.250000">
     <DockArea name="Position: y against reference r (rad)">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <limitY/>
       <curve name="/joint_states/servo/position" color="#1f77b4"/>
       <curve name="/servo/reference/servo/position" color="#ff7f0e"/>
      </plot>
     </DockArea>
     <DockArea name="Command u and the input the plant applied (V)">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <limitY/>
       <curve name="/servo/command/servo/effort" color="#1f77b4"/>
       <curve name="/joint_states/servo/effort" color="#ff7f0e"/>
      </plot>
     </DockArea>
     <DockArea name="DOB estimate δ against disturbance d (V)">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <limitY/>
       <curve name="/servo/controller_state/data[8]" color="#1f77b4"/>
       <curve name="/servo/disturbance/servo/effort" color="#ff7f0e"/>
      </plot>
     </DockArea>
     <DockArea name="DOB on (1) · supervisor fault (0 none, 1 DOB off, 2 held at 0 V) · saturated (1)">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <limitY/>
       <curve name="/servo/controller_state/data[10]" color="#1f77b4"/>
       <curve name="/servo/controller_state/data[12]" color="#ff7f0e"/>
       <curve name="/servo/controller_state/data[11]" color="#2ca02c"/>
      </plot>
     </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <currentTabIndex index="0"/>
 </tabbed_widget>
 <use_relative_time_offset enabled="1"/>
 <streaming_buffer_size value="60"/>
</root>
