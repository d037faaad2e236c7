<?xml version='1.0' encoding='UTF-8'?>
<!-- both spools of a two-axis run, from its CSV (spoolbench report RUN.mcap, format csv, into
     RUN.csv; time column t_s; the axes named hp and lp, as the demo names them): see
     dashboards/README.md -->
<root>
 <tabbed_widget name="Main Window" parent="main_window">
  <Tab tab_name="hp" containers="1">
   <Container>
    <DockSplitter orientation="-" sizes="0.250000;0.250000;0.250000;0.250000" count="4">
      <DockArea name="hp: tracking: reference x1d vs position y (m)">
       <plot mode="TimeSeries" flip_x="false" flip_y="false" style="Lines">
        <range left="0.000000" right="10.000000" bottom="-1.000000" top="1.000000"/>
        <limitY/>
        <curve name="hp/ref_position_m" color="#1f77b4"/>
        <curve name="hp/position_m" color="#aec7e8"/>
       </plot>
      </DockArea>
      <DockArea name="hp: tracking error y - x1d (m)">
       <plot mode="TimeSeries" flip_x="false" flip_y="false" style="Lines">
        <range left="0.000000" right="10.000000" bottom="-1.000000" top="1.000000"/>
        <limitY/>
        <curve name="hp/error_m" color="#1f77b4"/>
       </plot>
      </DockArea>
      <DockArea name="hp: disturbance: x4_hat vs true D (m/s^3)">
       <plot mode="TimeSeries" flip_x="false" flip_y="false" style="Lines">
        <range left="0.000000" right="10.000000" bottom="-1.000000" top="1.000000"/>
        <limitY/>
        <curve name="hp/x4_hat_m_s3" color="#1f77b4"/>
        <curve name="hp/true_disturbance_m_s3" color="#aec7e8"/>
       </plot>
      </DockArea>
      <DockArea name="hp: pilot command (V)">
       <plot mode="TimeSeries" flip_x="false" flip_y="false" style="Lines">
        <range left="0.000000" right="10.000000" bottom="-1.000000" top="1.000000"/>
        <limitY/>
        <curve name="hp/pilot_command_v" color="#1f77b4"/>
       </plot>
      </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <Tab tab_name="lp" containers="1">
   <Container>
    <DockSplitter orientation="-" sizes="0.250000;0.250000;0.250000;0.250000" count="4">
      <DockArea name="lp: tracking: reference x1d vs position y (m)">
       <plot mode="TimeSeries" flip_x="false" flip_y="false" style="Lines">
        <range left="0.000000" right="10.000000" bottom="-1.000000" top="1.000000"/>
        <limitY/>
        <curve name="lp/ref_position_m" color="#d62728"/>
        <curve name="lp/position_m" color="#ff9896"/>
       </plot>
      </DockArea>
      <DockArea name="lp: tracking error y - x1d (m)">
       <plot mode="TimeSeries" flip_x="false" flip_y="false" style="Lines">
        <range left="0.000000" right="10.000000" bottom="-1.000000" top="1.000000"/>
        <limitY/>
        <curve name="lp/error_m" color="#d62728"/>
       </plot>
      </DockArea>
      <DockArea name="lp: disturbance: x4_hat vs true D (m/s^3)">
       <plot mode="TimeSeries" flip_x="false" flip_y="false" style="Lines">
        <range left="0.000000" right="10.000000" bottom="-1.000000" top="1.000000"/>
        <limitY/>
        <curve name="lp/x4_hat_m_s3" color="#d62728"/>
        <curve name="lp/true_disturbance_m_s3" color="#ff9896"/>
       </plot>
      </DockArea>
      <DockArea name="lp: pilot command (V)">
       <plot mode="TimeSeries" flip_x="false" flip_y="false" style="Lines">
        <range left="0.000000" right="10.000000" bottom="-1.000000" top="1.000000"/>
        <limitY/>
        <curve name="lp/pilot_command_v" color="#d62728"/>
       </plot>
      </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <Tab tab_name="both spools" containers="1">
   <Container>
    <DockSplitter orientation="-" sizes="0.500000;0.500000" count="2">
      <DockArea name="positions y (m), hp and lp">
       <plot mode="TimeSeries" flip_x="false" flip_y="false" style="Lines">
        <range left="0.000000" right="10.000000" bottom="-1.000000" top="1.000000"/>
        <limitY/>
        <curve name="hp/position_m" color="#1f77b4"/>
        <curve name="lp/position_m" color="#d62728"/>
       </plot>
      </DockArea>
      <DockArea name="pilot commands (V), hp and lp">
       <plot mode="TimeSeries" flip_x="false" flip_y="false" style="Lines">
        <range left="0.000000" right="10.000000" bottom="-1.000000" top="1.000000"/>
        <limitY/>
        <curve name="hp/pilot_command_v" color="#1f77b4"/>
        <curve name="lp/pilot_command_v" color="#d62728"/>
       </plot>
      </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <currentTabIndex index="0"/>
 </tabbed_widget>
 <use_relative_time_offset enabled="1"/>
 <Plugins>
  <plugin ID="DataLoad CSV"/>
 </Plugins>
 <customMathEquations/>
 <snippets/>
</root>
