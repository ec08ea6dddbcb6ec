<?xml version="1.0" encoding="UTF-8"?>

<net version="1.20" junctionCornerDetail="5" limitTurnSpeed="5.500000" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="0.000000,0.000000" convBoundary="-76.000000,0.000000,910.000000,0.000000" origBoundary="-76.000000,0.000000,910.000000,0.000000" projParameter="!"/>

    <edge id="road" from="start" to="end" name="I-80, Emeryville" priority="1">
        <lane id="road_0" index="0" speed="70.000000" length="986.000000" width="3.660000" shape="-76.000000,-20.130000 910.000000,-20.130000"/>
        <lane id="road_1" index="1" speed="70.000000" length="986.000000" width="3.660000" shape="-76.000000,-16.470000 910.000000,-16.470000"/>
        <lane id="road_2" index="2" speed="70.000000" length="986.000000" width="3.660000" shape="-76.000000,-12.810000 910.000000,-12.810000"/>
        <lane id="road_3" index="3" speed="70.000000" length="986.000000" width="3.660000" shape="-76.000000,-9.150000 910.000000,-9.150000"/>
        <lane id="road_4" index="4" speed="70.000000" length="986.000000" width="3.660000" shape="-76.000000,-5.490000 910.000000,-5.490000"/>
        <lane id="road_5" index="5" speed="70.000000" length="986.000000" width="3.660000" shape="-76.000000,-1.830000 910.000000,-1.830000"/>
    </edge>

    <junction id="end" type="dead_end" x="910.000000" y="0.000000" incLanes="road_0 road_1 road_2 road_3 road_4 road_5" intLanes="" shape="910.000000,-21.960000 910.000000,0.000000"/>
    <junction id="start" type="dead_end" x="-76.000000" y="0.000000" incLanes="" intLanes="" shape="-76.000000,0.000000 -76.000000,-21.960000"/>

</net>
