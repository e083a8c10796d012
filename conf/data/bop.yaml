# A dataset in the BOP format (scene-wise: models/, <split>/<scene>/), converted once into
# data.cache_dir and read as YCB-Video (symlit/data/bop.py). For YCB-V from BOP:
#   python -m symlit.train data=bop data.root=/data/bop data.dataset=ycbv \
#       data.classes=YCBV/classes.txt data.symmetries=symmetries.txt data.ycb_models=YCBV/models
defaults:
  - base
_target_: symlit.data.bop_datamodule.BopDataModule
root: ???                       # the folder of BOP datasets
dataset: ycbv                   # the dataset's folder under root
train_split: train_real         # split folders, or null
val_split: null
test_split: test
targets: test_targets_bop19.json   # the test split's frames (null: every annotated image)
classes: null                   # class names, line k for obj_id k (default obj_000001, ...)
symmetries: null                # symmetries.txt in the frame of ycb_models (null: no planes; the axes come from models_info.json)
ycb_models: null                # <class>/points.xyz in the frame of symmetries.txt (null: the BOP models' own frame)
