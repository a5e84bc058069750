<annotation>
  <category>animal</category>
  <visible_bounds xmin="0.5" ymin="1.5" width="22" height="13"/>
  <keypoints>
    <keypoint name="L_F_Elbow" visible="1" x="3" y="4" z="0"/>
    <keypoint name="R_F_Knee" visible="1" x="5" y="9" z="0"/>
    <keypoint name="L_B_Paw" visible="1" x="20" y="14" z="0"/>
  </keypoints>
</annotation>
