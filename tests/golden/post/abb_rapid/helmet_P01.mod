MODULE helmet_P01
  ! part 1 of program helmet
  LOCAL CONST speeddata vh20_0 := [20.0,500,5000,1000];
  LOCAL CONST zonedata zh0_50 := [FALSE,0.50,0.50,0.50,0.050,0.50,0.050];
  LOCAL CONST robtarget p1 := [[10.0000,0.0000,149.7000],[0.034899497,0.000000000,0.999390827,0.000000000],[0,-1,0,0],[9E9,9E9,9E9,9E9,9E9,9E9]];
  LOCAL CONST robtarget p2 := [[20.0000,0.0000,148.7000],[0.069690081,-0.043513133,0.996614590,0.003042735],[0,-1,0,0],[9E9,9E9,9E9,9E9,9E9,9E9]];
  LOCAL CONST speeddata vh21_0 := [21.0,500,5000,1000];
  LOCAL CONST robtarget p3 := [[30.0000,0.0000,147.0000],[0.096980563,-0.085074908,0.991311600,0.025658189],[0,-1,0,0],[9E9,9E9,9E9,9E9,9E9,9E9]];

  PROC helmet_P01_run()
    ! motions 1..3
    ! pass 0 contact from point 1
    MoveL p1, vh20_0, zh0_50, tHelmetcam\WObj:=wHelmetcam;
    MoveL p2, vh20_0, zh0_50, tHelmetcam\WObj:=wHelmetcam;
    MoveL p3, vh21_0, fine, tHelmetcam\WObj:=wHelmetcam;
  ENDPROC
ENDMODULE
