# CCPPO: stage i trains on N copies of each level 1..i (cumulative curriculum).
name: ccppo
schedule: cumulative
