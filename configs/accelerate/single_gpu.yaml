# One GPU: accelerate launch --config_file configs/accelerate/single_gpu.yaml -m laviplan.cli sft --config ...
compute_environment: LOCAL_MACHINE
distributed_type: 'NO'
num_machines: 1
num_processes: 1
mixed_precision: bf16
gpu_ids: '0'
