# Table I at CPU scale on simulated water pouring (recipes/configs/data_cpu.yaml collects the data):
#   python -m data_tools.collect --config_path recipes/configs/data_cpu.yaml --tasks '[water]'
#   python recipes/table1.py --config_path recipes/configs/table1_cpu.yaml
# Every net gets the same 24-epoch budget (paper §4.2: 200 each; Net3 100 + 100). Net3 splits it
# 8 ConLoss + 16 CroMLoss so the three nets of three seeds finish in about an hour on 2 cores.
train: !include encoder_cpu.yaml
dataset:
  root: outputs/datasets/cpu/water
scale: cpu
con_epochs: 8
crom_epochs: 16
seeds: [0, 1, 2]
tag: sim_water
