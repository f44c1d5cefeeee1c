MODULE helmet_P02
  ! part 2 of program helmet
  LOCAL CONST speeddata vh100_0 := [100.0,500,5000,1000];
  LOCAL CONST jointtarget j4 := [[14.00000,-76.00000,104.00000,160.00000,-25.00000,-130.00000],[9E9,9E9,9E9,9E9,9E9,9E9]];
  LOCAL CONST speeddata vh20_0 := [20.0,500,5000,1000];
  LOCAL CONST zonedata zh0_50 := [FALSE,0.50,0.50,0.50,0.050,0.50,0.050];
  LOCAL CONST robtarget p5 := [[30.0000,10.0000,146.7000],[0.089832643,-0.175260338,0.980373653,-0.009022842],[-1,1,-2,5],[9E9,9E9,9E9,9E9,9E9,9E9]];
  LOCAL CONST robtarget p6 := [[20.0000,10.0000,148.3000],[0.068102967,-0.215912378,0.973917799,0.015098064],[-1,1,-2,5],[9E9,9E9,9E9,9E9,9E9,9E9]];

  PROC helmet_P02_run()
    ! motions 4..6
    ! pass 1 transition from point 4
    ! configuration change: joint move
    MoveAbsJ j4\NoEOffs, vh100_0, fine, tHelmetcam\WObj:=wHelmetcam;
    ! pass 1 contact from point 5
    MoveL p5, vh20_0, zh0_50, tHelmetcam\WObj:=wHelmetcam;
    MoveL p6, vh20_0, fine, tHelmetcam\WObj:=wHelmetcam;
  ENDPROC
ENDMODULE
