# Table I at the paper's scale (§4.2): ResNet50 at 244 px (recipes/configs/encoder_paper.yaml),
# Net1 200 ConLoss epochs, Net2 200 CroMLoss epochs, Net3 100 + 100; three seeds. Needs a GPU.
#   python -m data_tools.collect --config_path recipes/configs/data_paper.yaml --tasks '[water]'
#   python recipes/table1.py --config_path recipes/configs/table1_paper.yaml
train: !include encoder_paper.yaml
dataset:
  root: outputs/datasets/paper/water
scale: paper
con_epochs: 100
crom_epochs: 100
seeds: [0, 1, 2]
tag: sim_water
