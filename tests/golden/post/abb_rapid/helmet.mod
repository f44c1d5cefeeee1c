MODULE helmet
  PERS tooldata tHelmetcam := [TRUE,[[0.0000,20.0000,180.0000],[0.991444861,0.000000000,0.130526192,0.000000000]],[2.500,[0.000,0.000,80.000],[1,0,0,0],0,0,0]];
  PERS wobjdata wHelmetcam := [FALSE,TRUE,"",[[900.0000,100.0000,250.0000],[0.965925826,0.000000000,0.000000000,0.258819045]],[[0,0,0],[1,0,0,0]]];
  LOCAL CONST jointtarget jStart := [[10.00000,-80.00000,100.00000,5.00000,40.00000,-20.00000],[9E9,9E9,9E9,9E9,9E9,9E9]];

  PROC main()
    ! helmetcam: 7 points, robot example, feed 20.0 mm/s
    ConfL \On;
    ! start: joint move to point 0 of 7
    MoveAbsJ jStart\NoEOffs, v100, fine, tHelmetcam\WObj:=wHelmetcam;
    helmet_P01_run;
    helmet_P02_run;
    ! helmetcam: end of path
  ENDPROC
ENDMODULE
