<?xml version="1.0"?>
<!-- Root of the resource package `balance_mpc`: the models this project ships, reached as
     package://balance_mpc/humanoid/... (balance_mpc.models.humanoid adds this file to a
     Parser's package map). Nothing here refers to another package. -->
<package format="2">
  <name>balance_mpc</name>
  <version>0.1.0</version>
  <description>Models of balance_mpc: a human-sized sagittal-plane humanoid built from
    Winter's anthropometric table (Dempster's data), for push-recovery simulations.</description>
  <maintainer email="balance-mpc@example.org">balance_mpc</maintainer>
  <license>BSD-3-Clause</license>
</package>
