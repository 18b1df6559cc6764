/* An STM32F4-class part: 1 MB of flash, 256 KB of RAM. An image that does not fit fails to
   link. QEMU's mps2-an386 maps more of both at these addresses, so the same image runs there. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 1024K
  RAM   : ORIGIN = 0x20000000, LENGTH = 256K
}
