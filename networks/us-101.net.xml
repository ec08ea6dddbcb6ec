<?xml version="1.0" encoding="UTF-8"?>

<net version="1.20" junctionCornerDetail="5" limitTurnSpeed="5.500000" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="0.000000,0.000000" convBoundary="-450.000000,0.000000,773.000000,0.000000" origBoundary="-450.000000,0.000000,773.000000,0.000000" projParameter="!"/>

    <edge id="road" from="start" to="end" name="USA_US101-22_1_T-1" priority="1">
        <lane id="road_0" index="0" speed="70.000000" length="1223.000000" width="3.800599" shape="-450.000000,-19.040585 773.000000,-19.040585"/>
        <lane id="road_1" index="1" speed="70.000000" length="1223.000000" width="3.628357" shape="-450.000000,-15.326106 773.000000,-15.326106"/>
        <lane id="road_2" index="2" speed="70.000000" length="1223.000000" width="3.336821" shape="-450.000000,-11.843517 773.000000,-11.843517"/>
        <lane id="road_3" index="3" speed="70.000000" length="1223.000000" width="3.296243" shape="-450.000000,-8.526986 773.000000,-8.526986"/>
        <lane id="road_4" index="4" speed="70.000000" length="1223.000000" width="3.371213" shape="-450.000000,-5.193257 773.000000,-5.193257"/>
        <lane id="road_5" index="5" speed="70.000000" length="1223.000000" width="3.507651" shape="-450.000000,-1.753826 773.000000,-1.753826"/>
    </edge>

    <junction id="end" type="dead_end" x="773.000000" y="0.000000" incLanes="road_0 road_1 road_2 road_3 road_4 road_5" intLanes="" shape="773.000000,-20.940884 773.000000,0.000000"/>
    <junction id="start" type="dead_end" x="-450.000000" y="0.000000" incLanes="" intLanes="" shape="-450.000000,0.000000 -450.000000,-20.940884"/>

</net>
