# CPPO: stage i trains on N*i copies of level i alone (as many envs as CCPPO).
name: cppo
schedule: sequential
