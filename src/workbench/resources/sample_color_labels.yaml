# all_seaing color_label_mappings for the sample scenario: colour name -> label id
# (the class ids of the generated scene's classes, workbench.sim: box 0, person 1).
box: 0
person: 1
