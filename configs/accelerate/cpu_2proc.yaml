# Two CPU processes (what the tests use; a laptop check of the distributed path):
# accelerate launch --config_file configs/accelerate/cpu_2proc.yaml -m laviplan.cli sft --config configs/laviplan/tiny_sft.yaml
compute_environment: LOCAL_MACHINE
distributed_type: MULTI_CPU
num_machines: 1
num_processes: 2
use_cpu: true
mixed_precision: 'no'
