<?xml version='1.0' encoding='UTF-8'?>
<!-- spoolbench run logs (MCAP, ros2msg + CDR): see dashboards/README.md -->
<root>
 <tabbed_widget name="Main Window" parent="main_window">
  <Tab tab_name="control" containers="1">
   <Container>
    <DockSplitter orientation="-" sizes="0.250000;0.250000;0.250000;0.250000" count="4">
      <DockArea name="tracking: reference x1d vs position y (m)">
       <plot mode="TimeSeries" flip_x="false" flip_y="false" style="Lines">
        <range left="0.000000" right="10.000000" bottom="-1.000000" top="1.000000"/>
        <limitY/>
        <curve name="/control/ref_position_m" color="#1f77b4"/>
        <curve name="/control/position_m" color="#d62728"/>
       </plot>
      </DockArea>
      <DockArea name="tracking error y - x1d (m)">
       <plot mode="TimeSeries" flip_x="false" flip_y="false" style="Lines">
        <range left="0.000000" right="10.000000" bottom="-1.000000" top="1.000000"/>
        <limitY/>
        <curve name="/control/error_m" color="#1f77b4"/>
       </plot>
      </DockArea>
      <DockArea name="disturbance: x4_hat vs true D (m/s^3)">
       <plot mode="TimeSeries" flip_x="false" flip_y="false" style="Lines">
        <range left="0.000000" right="10.000000" bottom="-1.000000" top="1.000000"/>
        <limitY/>
        <curve name="/control/x4_hat_m_s3" color="#1f77b4"/>
        <curve name="/control/true_disturbance_m_s3" color="#d62728"/>
       </plot>
      </DockArea>
      <DockArea name="pilot command (V)">
       <plot mode="TimeSeries" flip_x="false" flip_y="false" style="Lines">
        <range left="0.000000" right="10.000000" bottom="-1.000000" top="1.000000"/>
        <limitY/>
        <curve name="/control/pilot_command_v" color="#1f77b4"/>
       </plot>
      </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <Tab tab_name="timing" containers="1">
   <Container>
    <DockSplitter orientation="-" sizes="0.333333;0.333333;0.333333" count="3">
      <DockArea name="wake-up latency (ns)">
       <plot mode="TimeSeries" flip_x="false" flip_y="false" style="Lines">
        <range left="0.000000" right="10.000000" bottom="-1.000000" top="1.000000"/>
        <limitY/>
        <curve name="/timing/wake_latency_ns" color="#1f77b4"/>
        <curve name="/timing/wake_latency_max_ns" color="#d62728"/>
       </plot>
      </DockArea>
      <DockArea name="execution time (ns)">
       <plot mode="TimeSeries" flip_x="false" flip_y="false" style="Lines">
        <range left="0.000000" right="10.000000" bottom="-1.000000" top="1.000000"/>
        <limitY/>
        <curve name="/timing/exec_ns" color="#1f77b4"/>
        <curve name="/timing/exec_max_ns" color="#d62728"/>
       </plot>
      </DockArea>
      <DockArea name="overruns and missed feedback (cumulative)">
       <plot mode="TimeSeries" flip_x="false" flip_y="false" style="Lines">
        <range left="0.000000" right="10.000000" bottom="-1.000000" top="1.000000"/>
        <limitY/>
        <curve name="/timing/overruns_total" color="#1f77b4"/>
        <curve name="/timing/missed_feedback_total" color="#d62728"/>
       </plot>
      </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <Tab tab_name="bus and events" containers="1">
   <Container>
    <DockSplitter orientation="-" sizes="0.333333;0.333333;0.333333" count="3">
      <DockArea name="CAN frames: id (one dot per frame)">
       <plot mode="TimeSeries" flip_x="false" flip_y="false" style="Dots">
        <range left="0.000000" right="10.000000" bottom="-1.000000" top="1.000000"/>
        <limitY/>
        <curve name="/can/frames/id" color="#1f77b4"/>
       </plot>
      </DockArea>
      <DockArea name="CAN frames: direction (0 rx, 1 tx) and DLC">
       <plot mode="TimeSeries" flip_x="false" flip_y="false" style="Dots">
        <range left="0.000000" right="10.000000" bottom="-1.000000" top="1.000000"/>
        <limitY/>
        <curve name="/can/frames/direction" color="#1f77b4"/>
        <curve name="/can/frames/dlc" color="#d62728"/>
       </plot>
      </DockArea>
      <DockArea name="events: level (2 info, 3 warning, 4 error, 5 fatal)">
       <plot mode="TimeSeries" flip_x="false" flip_y="false" style="Dots">
        <range left="0.000000" right="10.000000" bottom="-1.000000" top="1.000000"/>
        <limitY/>
        <curve name="/events/level" color="#1f77b4"/>
       </plot>
      </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <currentTabIndex index="0"/>
 </tabbed_widget>
 <use_relative_time_offset enabled="1"/>
 <!-- - - - - - - - - - - - - - - -->
 <Plugins>
  <plugin ID="DataLoad MCAP"/>
 </Plugins>
 <!-- - - - - - - - - - - - - - - -->
 <customMathEquations/>
 <snippets/>
</root>
