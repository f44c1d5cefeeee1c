MODULE helmet
  PERS tooldata tHelmetcam := [TRUE,[[0.0000,20.0000,180.0000],[0.991444861,0.000000000,0.130526192,0.000000000]],[2.500,[0.000,0.000,80.000],[1,0,0,0],0,0,0]];
  PERS loaddata ldHelmetcam := [2.500,[0.000,0.000,80.000],[1,0,0,0],0,0,0];
  PERS wobjdata wHelmetcam := [FALSE,TRUE,"",[[900.0000,100.0000,250.0000],[0.965925826,0.000000000,0.000000000,0.258819045]],[[0,0,0],[1,0,0,0]]];
  LOCAL CONST jointtarget jStart := [[10.00000,-80.00000,100.00000,5.00000,40.00000,-20.00000],[9E9,9E9,9E9,9E9,9E9,9E9]];
  LOCAL CONST speeddata vh20_0 := [20.0,500,5000,1000];
  LOCAL CONST zonedata zh0_50 := [FALSE,0.50,0.50,0.50,0.050,0.50,0.050];
  LOCAL CONST robtarget p1 := [[10.0000,0.0000,149.7000],[0.034899497,0.000000000,0.999390827,0.000000000],[0,-1,0,0],[9E9,9E9,9E9,9E9,9E9,9E9]];
  LOCAL CONST robtarget p2 := [[20.0000,0.0000,148.7000],[0.069690081,-0.043513133,0.996614590,0.003042735],[0,-1,0,0],[9E9,9E9,9E9,9E9,9E9,9E9]];
  LOCAL CONST speeddata vh21_0 := [21.0,500,5000,1000];
  LOCAL CONST robtarget p3 := [[30.0000,0.0000,147.0000],[0.096980563,-0.085074908,0.991311600,0.025658189],[0,-1,0,0],[9E9,9E9,9E9,9E9,9E9,9E9]];
  LOCAL CONST speeddata vh100_0 := [100.0,500,5000,1000];
  LOCAL CONST jointtarget j4 := [[14.00000,-76.00000,104.00000,160.00000,-25.00000,-130.00000],[9E9,9E9,9E9,9E9,9E9,9E9]];
  LOCAL CONST robtarget p5 := [[30.0000,10.0000,146.7000],[0.089832643,-0.175260338,0.980373653,-0.009022842],[-1,1,-2,5],[9E9,9E9,9E9,9E9,9E9,9E9]];
  LOCAL CONST robtarget p6 := [[20.0000,10.0000,148.3000],[0.068102967,-0.215912378,0.973917799,0.015098064],[-1,1,-2,5],[9E9,9E9,9E9,9E9,9E9,9E9]];

  PROC main()
    ! helmetcam: 7 points, robot example, feed 20.0 mm/s
    ConfL \On;
    ! start: joint move to point 0 of 7
    MoveAbsJ jStart\NoEOffs, v100, fine, tHelmetcam\WObj:=wHelmetcam;
    ! pass 0 contact from point 1
    FCCalib ldHelmetcam;
    FCPress1LStart p1, vh20_0, \Fz:=16.7, 80, \ForceChange:=100.0\PosSupvDist:=4.0, zh0_50, tHelmetcam\WObj:=wHelmetcam;
    FCPressL p2, vh20_0, 25.0, zh0_50, tHelmetcam\WObj:=wHelmetcam;
    FCPressEnd p3, vh21_0, tHelmetcam\WObj:=wHelmetcam;
    FCDeact;
    ! pass 1 transition from point 4
    ! configuration change: joint move
    MoveAbsJ j4\NoEOffs, vh100_0, fine, tHelmetcam\WObj:=wHelmetcam;
    ! pass 1 contact from point 5
    FCCalib ldHelmetcam;
    FCPress1LStart p5, vh20_0, \Fz:=16.7, 80, \ForceChange:=100.0\PosSupvDist:=4.0, zh0_50, tHelmetcam\WObj:=wHelmetcam;
    FCPressEnd p6, vh20_0, tHelmetcam\WObj:=wHelmetcam;
    FCDeact;
    ! helmetcam: end of path
  ENDPROC
ENDMODULE
