<?xml version='1.0' encoding='UTF-8'?>
<root>
 <tabbed_widget name="Main Window" parent="main_window">
  <Tab tab_name="paper Figs. 3-6" containers="1">
   <Container>
    <DockSplitter orientation="-" sizes="0.250000;0.250000;0.250000;0.250000" count="4">
     <DockArea name="Fig. 3 heading (rad)">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <range left="0" right="30" top="1" bottom="-1"/>
       <limitY/>
       <curve name="/controller/ref_heading" color="#1f77b4"/>
       <curve name="/truth/heading" color="#d62728"/>
       <curve name="/controller/meas_heading" color="#1ac938"/>
      </plot>
     </DockArea>
     <DockArea name="Fig. 4 tilt (rad)">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <range left="0" right="30" top="1" bottom="-1"/>
       <limitY/>
       <curve name="/controller/ref_tilt" color="#1f77b4"/>
       <curve name="/truth/tilt" color="#d62728"/>
       <curve name="/controller/meas_tilt" color="#1ac938"/>
      </plot>
     </DockArea>
     <DockArea name="Fig. 5 velocity (m/s)">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <range left="0" right="30" top="1" bottom="-1"/>
       <limitY/>
       <curve name="/controller/ref_speed" color="#1f77b4"/>
       <curve name="/truth/speed" color="#d62728"/>
       <curve name="/controller/meas_speed" color="#1ac938"/>
      </plot>
     </DockArea>
     <DockArea name="Fig. 6 wheel torques (N m)">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <range left="0" right="30" top="1" bottom="-1"/>
       <limitY/>
       <curve name="/controller/torque_limited_left" color="#1f77b4"/>
       <curve name="/controller/torque_limited_right" color="#d62728"/>
       <curve name="/controller/torque_commanded_left" color="#1ac938"/>
       <curve name="/controller/torque_commanded_right" color="#ff7f0e"/>
       <curve name="/truth/applied_torque_left" color="#9467bd"/>
       <curve name="/truth/applied_torque_right" color="#17becf"/>
      </plot>
     </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <Tab tab_name="bus" containers="1">
   <Container>
    <DockSplitter orientation="-" sizes="0.250000;0.250000;0.250000;0.250000" count="4">
     <DockArea name="IMU_TILT">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <range left="0" right="30" top="1" bottom="-1"/>
       <limitY/>
       <curve name="/can/IMU_TILT/TILT" color="#1f77b4"/>
       <curve name="/can/IMU_TILT/TILT_RATE" color="#d62728"/>
      </plot>
     </DockArea>
     <DockArea name="wheel commands">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <range left="0" right="30" top="1" bottom="-1"/>
       <limitY/>
       <curve name="/can/WHEEL_L_CMD/TORQUE_REQ" color="#1f77b4"/>
       <curve name="/can/WHEEL_R_CMD/TORQUE_REQ" color="#d62728"/>
      </plot>
     </DockArea>
     <DockArea name="wheel status">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <range left="0" right="30" top="1" bottom="-1"/>
       <limitY/>
       <curve name="/can/WHEEL_L_STATUS/WHEEL_SPEED" color="#1f77b4"/>
       <curve name="/can/WHEEL_R_STATUS/WHEEL_SPEED" color="#d62728"/>
      </plot>
     </DockArea>
     <DockArea name="network weight norms">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <range left="0" right="30" top="1" bottom="-1"/>
       <limitY/>
       <curve name="/controller/weight_norm_heading" color="#1f77b4"/>
       <curve name="/controller/weight_norm_tilt" color="#d62728"/>
      </plot>
     </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <currentTabIndex index="0"/>
 </tabbed_widget>
 <use_relative_time_offset enabled="0"/>
 <Plugins>
  <plugin ID="DataLoad MCAP"/>
 </Plugins>
 <previouslyLoaded_Datafiles/>
 <customMathEquations/>
 <snippets/>
</root>
