<?xml version="1.0" encoding="UTF-8"?>

<net version="1.20" junctionCornerDetail="5" limitTurnSpeed="5.500000" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="0.000000,0.000000" convBoundary="-441.000000,0.000000,721.000000,0.000000" origBoundary="-441.000000,0.000000,721.000000,0.000000" projParameter="!"/>

    <edge id="road" from="start" to="end" name="I-80, Emeryville" priority="1">
        <lane id="road_0" index="0" speed="70.000000" length="1162.000000" width="4.105600" shape="-441.000000,-24.306900 721.000000,-24.306900"/>
        <lane id="road_1" index="1" speed="70.000000" length="1162.000000" width="3.945300" shape="-441.000000,-20.281450 721.000000,-20.281450"/>
        <lane id="road_2" index="2" speed="70.000000" length="1162.000000" width="3.814700" shape="-441.000000,-16.401450 721.000000,-16.401450"/>
        <lane id="road_3" index="3" speed="70.000000" length="1162.000000" width="3.806100" shape="-441.000000,-12.591050 721.000000,-12.591050"/>
        <lane id="road_4" index="4" speed="70.000000" length="1162.000000" width="3.691400" shape="-441.000000,-8.842300 721.000000,-8.842300"/>
        <lane id="road_5" index="5" speed="70.000000" length="1162.000000" width="3.507000" shape="-441.000000,-5.243100 721.000000,-5.243100"/>
        <lane id="road_6" index="6" speed="70.000000" length="1162.000000" width="3.489600" shape="-441.000000,-1.744800 721.000000,-1.744800"/>
    </edge>

    <junction id="end" type="dead_end" x="721.000000" y="0.000000" incLanes="road_0 road_1 road_2 road_3 road_4 road_5 road_6" intLanes="" shape="721.000000,-26.359700 721.000000,0.000000"/>
    <junction id="start" type="dead_end" x="-441.000000" y="0.000000" incLanes="" intLanes="" shape="-441.000000,0.000000 -441.000000,-26.359700"/>

</net>
