# 8 GPUs, DDP: accelerate launch --config_file configs/accelerate/multi_gpu_ddp.yaml -m laviplan.cli sft --config ...
# Change num_processes to the number of GPUs (and the recipe's gradient_accumulation_steps to keep batch 128).
compute_environment: LOCAL_MACHINE
distributed_type: MULTI_GPU
num_machines: 1
num_processes: 8
mixed_precision: bf16
gpu_ids: all
