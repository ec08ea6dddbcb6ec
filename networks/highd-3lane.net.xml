<?xml version="1.0" encoding="UTF-8"?>

<net version="1.20" junctionCornerDetail="5" limitTurnSpeed="5.500000" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="0.000000,0.000000" convBoundary="-450.000000,0.000000,870.000000,0.000000" origBoundary="-450.000000,0.000000,870.000000,0.000000" projParameter="!"/>

    <edge id="road" from="start" to="end" name="highd-3lane" priority="1">
        <lane id="road_0" index="0" speed="70.000000" length="1320.000000" width="3.750000" shape="-450.000000,-9.375000 870.000000,-9.375000"/>
        <lane id="road_1" index="1" speed="70.000000" length="1320.000000" width="3.750000" shape="-450.000000,-5.625000 870.000000,-5.625000"/>
        <lane id="road_2" index="2" speed="70.000000" length="1320.000000" width="3.750000" shape="-450.000000,-1.875000 870.000000,-1.875000"/>
    </edge>

    <junction id="end" type="dead_end" x="870.000000" y="0.000000" incLanes="road_0 road_1 road_2" intLanes="" shape="870.000000,-11.250000 870.000000,0.000000"/>
    <junction id="start" type="dead_end" x="-450.000000" y="0.000000" incLanes="" intLanes="" shape="-450.000000,0.000000 -450.000000,-11.250000"/>

</net>
