<?xml version="1.0"?>
<package format="2">
  <name>toro_balance</name>
  <version>0.1.0</version>
  <description>Models of the toro-balance project: the humanoid TORO and its scenes.</description>
  <maintainer email="toro-balance@example.invalid">toro-balance developers</maintainer>
  <license>BSD-3-Clause</license>
</package>
