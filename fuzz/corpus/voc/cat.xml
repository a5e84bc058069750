<annotation>
  <category>animal</category>
  <visible_bounds xmin="1" ymin="2" width="28" height="29"/>
  <keypoints>
    <keypoint name="L_EarBase" visible="1" x="5" y="6" z="0"/>
    <keypoint name="R_EarBase" visible="1" x="7" y="6" z="0"/>
    <keypoint name="Throat" visible="1" x="6" y="12" z="0"/>
  </keypoints>
</annotation>
